# The shipped checkpoint: cpu preset on SynthDrive, dense supervision first, then the simulated
# lidar (the paper's sequential "K + VK" training of DeepV2cD*), sized for 2 CPU cores and about an
# hour. Adam instead of the paper's RMSProp: with a few thousand steps it reaches a usable model;
# configs/paper-vkitti2-kitti.yaml keeps the paper's RMSProp schedule.
model: {preset: cpu}
seed: 0
optimizer: adam
grad_clip: 1.0
checkpoint_every: 100
val_every: 400
val_clips: 16
log_every: 20
threads: 1
stages:
  - {name: motion, kind: motion, data: synthdrive, train_clips: 1000, steps: 400, batch_size: 2,
     lr_motion: 3.0e-4}
  - {name: dense, kind: joint, data: synthdrive, train_clips: 1000, steps: 1500, batch_size: 2,
     lr_depth: 1.0e-3, lr_motion: 1.0e-4, gt_pose_fraction: 0.25}
  - {name: lidar, kind: joint, data: synthdrive-lidar, train_clips: 1000, steps: 400, batch_size: 2,
     lr_depth: 2.0e-4, lr_motion: 2.0e-5, gt_pose_fraction: 0.0, gt_depth_start: 0.5}
