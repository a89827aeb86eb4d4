# Third part of the shipped checkpoint's training, started from the dense + lidar model
# (--set init=PATH): the first dense run was stopped before its learning rate decayed, so dense
# ground truth again at a fifth of that rate (and a fifth again after 70 % of the steps), on 2000
# clips, then a short lidar pass so that the simulated lidar ("K") stays the last data set seen.
model: {preset: cpu}
seed: 4
optimizer: adam
grad_clip: 1.0
checkpoint_every: 100
val_every: 400
val_clips: 16
log_every: 20
threads: 1
stages:
  - {name: dense, kind: joint, data: synthdrive, train_clips: 2000, steps: 800, batch_size: 2,
     lr_depth: 2.0e-4, lr_motion: 2.0e-5, lr_decay_at: 0.7, pose_grad_after: 0}
  - {name: lidar, kind: joint, data: synthdrive-lidar, train_clips: 2000, steps: 200, batch_size: 2,
     lr_depth: 4.0e-5, lr_motion: 4.0e-6, pose_grad_after: 0}
