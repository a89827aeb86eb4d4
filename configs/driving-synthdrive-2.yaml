# The driving model, part 1b: more SynthDrive at 96 x 320 from part 1's model (set init with
# --set init=PATH): dense ground truth at a lower learning rate, then a short simulated-lidar pass.
model: {preset: cpu, height: 96, width: 320}
seed: 4
optimizer: adam
precision: auto  # bf16 where the hardware has fast bf16 (the recorded runs: AMX), fp32 elsewhere
grad_clip: 1.0
checkpoint_every: 50
val_every: 250
val_clips: 16
log_every: 20
threads: 1
stages:
  - {name: dense, kind: joint, data: synthdrive, train_clips: 1000, steps: 600, batch_size: 2,
     lr_depth: 2.0e-4, lr_motion: 2.0e-5, pose_grad_after: 0}
  - {name: lidar, kind: joint, data: synthdrive-lidar, train_clips: 1000, steps: 150, batch_size: 2,
     lr_depth: 5.0e-5, lr_motion: 5.0e-6, pose_grad_after: 0}
