# Second half of the shipped checkpoint's training: the simulated lidar ("K") after the dense
# SynthDrive run ("VK"), started from that run's model (set init with --set init=PATH).
model: {preset: cpu}
seed: 1
optimizer: adam
grad_clip: 1.0
checkpoint_every: 100
val_every: 200
val_clips: 16
log_every: 20
threads: 1
stages:
  - {name: lidar, kind: joint, data: synthdrive-lidar, train_clips: 1000, steps: 400, batch_size: 2,
     lr_depth: 2.0e-4, lr_motion: 2.0e-5, lr_decay_at: 0.8, pose_grad_after: 0}
