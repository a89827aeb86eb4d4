# Tried and not shipped (docs/training.md: on the real NYU and ScanNet clips the exposure changes
# it trains for move neither model, and it costs accuracy on clean frames): the indoor model,
# part 6, from part 4 (--set init=PATH: the part-4 model, weights/deepv2cd-indoor). A hand-held
# camera's auto exposure changes the frames' brightness from one to the next, and its shake blurs
# them; SynthRoom locks the exposure for a clip and renders sharp frames. Trained that way, the
# part-4 model's rotation error on SynthRoom's 3-frame test clips grows from 0.89 to 1.04 degrees
# when each frame's levels are scaled by up to +-5 %, and to 1.82 at +-15 %; the motion network
# alone goes from 1.83 to 4.26, worse than identity poses (3.03; benchmarks/frame_changes.py).
# Part 6 trains both networks on frames with their own exposure (augment.frame_gain) and, one in
# three, blurred (augment.blur_p), then the motion network alone, each stage ending with the
# moving average of its weights.
model: {preset: cpu-indoor}
seed: 7
optimizer: adam
precision: auto  # bf16 where the CPU or GPU has fast bf16, fp32 elsewhere; the record says which
grad_clip: 1.0
checkpoint_every: 100
val_every: 1000
val_clips: 16
log_every: 50
threads: 1
loss: {target: 1.0}
augment: {frame_gain: 0.12, blur_p: 0.33, blur_px: 5}
stages:
  - {name: exposure-joint, kind: joint, data: synthroom, train_clips: 20000, steps: 1000, batch_size: 2,
     lr_depth: 1.5e-4, lr_motion: 5.0e-5, pose_grad_after: 0, ema_decay: 0.998}
  - {name: exposure-motion, kind: motion, data: synthroom, train_clips: 20000, steps: 1000, batch_size: 2,
     lr_motion: 5.0e-5, lr_decay_at: 0.7, ema_decay: 0.998}
