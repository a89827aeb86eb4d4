# The indoor model, part 2, from part 1 (--set init=RUN1/model). After part 1 the depth is good
# (SynthRoom test abs rel 0.165 against 0.305 for a constant depth) but the motion network barely
# beats identity poses, even fed the true depth: through the Gauss-Newton solve alone its
# residual-flow network learns almost no correction (docs/training.md, loss.target). Part 2
# therefore supervises the Gauss-Newton targets directly (loss.target), first in a motion stage on
# the true depth, then in a joint stage at a lower rate.
model: {preset: cpu-indoor}
seed: 1
optimizer: adam
precision: auto  # bf16 where the hardware has fast bf16 (the recorded runs: AMX), fp32 elsewhere
grad_clip: 1.0
checkpoint_every: 100
val_every: 500
val_clips: 16
log_every: 20
threads: 1
loss: {target: 1.0}
stages:
  - {name: motion-2, kind: motion, data: synthroom, train_clips: 20000, steps: 1500, batch_size: 2,
     lr_motion: 3.0e-4}
  - {name: dense-2, kind: joint, data: synthroom, train_clips: 20000, steps: 1500, batch_size: 2,
     lr_depth: 1.5e-4, lr_motion: 5.0e-5, pose_grad_after: 0}
