# The shipped checkpoint: cpu preset on SynthDrive, dense supervision then simulated lidar
# (the paper's "K + VK" sequential training, DeepV2cD*). About an hour on 2 CPU cores.
model: {preset: cpu}
seed: 0
optimizer: rmsprop
grad_clip: 1.0
checkpoint_every: 200
val_every: 500
val_clips: 16
log_every: 20
threads: 2
stages:
  - {name: motion, kind: motion, data: synthdrive, steps: 400, batch_size: 2, lr_motion: 1.0e-4}
  - {name: dense, kind: joint, data: synthdrive, train_clips: 4000, steps: 3000, batch_size: 2,
     lr_depth: 1.0e-3, lr_motion: 1.0e-4, gt_pose_fraction: 0.1}
  - {name: lidar, kind: joint, data: synthdrive-lidar, train_clips: 4000, steps: 1000, batch_size: 2,
     lr_depth: 2.0e-4, lr_motion: 2.0e-5, gt_pose_fraction: 0.0, gt_depth_start: 0.5}
