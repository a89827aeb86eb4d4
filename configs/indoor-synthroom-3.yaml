# The indoor model, part 3, from part 2 (--set init=PATH: the part-2 run's model). After part 2
# the poses were still weak (SynthRoom test rotation error 4.3 degrees where identity poses score
# 5.6) while the depth was good: part 3 trains the motion network alone, for longer, on the true
# depth with the Gauss-Newton targets supervised (loss.target); the depth network is not touched.
# A joint stage after it (1200 steps, lr_depth 1e-4, lr_motion 0) made DeepV2cD's depth worse on
# the test split (abs rel 0.164 -> 0.183) and its poses with it (benchmarks/results/indoor.md), so
# the recipe stops here.
model: {preset: cpu-indoor}
seed: 3
optimizer: adam
precision: auto  # bf16 where the hardware has fast bf16 (the recorded runs: AMX), fp32 elsewhere
grad_clip: 1.0
checkpoint_every: 100
val_every: 1000
val_clips: 16
log_every: 50
threads: 1
loss: {target: 1.0}
stages:
  - {name: motion-3, kind: motion, data: synthroom, train_clips: 20000, steps: 4000, batch_size: 2,
     lr_motion: 2.0e-4}
