# Tried and not shipped (docs/training.md): the indoor model, part 7, from part 6 (--set
# init=PATH: the part-6 model). Part 6's joint stage made the depth indifferent to exposure
# changes but, as every joint stage after the motion stages did, cost the motion network some of
# its accuracy on clean frames (SynthRoom test, 5-frame clips: rotation 1.42 -> 1.71 degrees);
# this part trains the motion network alone again, on the same changing frames, ending with the
# moving average of its weights. The depth network is not touched.
model: {preset: cpu-indoor}
seed: 8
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
  - {name: exposure-motion-2, kind: motion, data: synthroom, train_clips: 20000, steps: 1500, batch_size: 2,
     lr_motion: 5.0e-5, lr_decay_at: 0.7, ema_decay: 0.998}
