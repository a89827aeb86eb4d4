# Third part of the shipped checkpoint's training, started from the dense + lidar model
# (--set init=PATH). Two things the first parts left the motion network without:
# - SynthDrive drives forward and level, so the motion network learned that prior; motion
#   augmentation (still frames and pure rotations of the neighbours, exact for any scene) shows it
#   cameras that turn and stand still;
# - through the Gauss-Newton solve alone, the residual-flow network learned almost no correction in
#   a few thousand steps; loss.target supervises its targets directly (not in the paper).
# Then dense ground truth again and the lidar, with smaller learning rates, on 2000 clips.
model: {preset: cpu}
seed: 2
optimizer: adam
grad_clip: 1.0
checkpoint_every: 100
val_every: 600
val_clips: 16
log_every: 20
threads: 1
augment: {rotation_deg: 4.0, rotation_p: 0.5, still_p: 0.15}
loss: {target: 1.0}
stages:
  - {name: motion-aug, kind: motion, data: synthdrive, train_clips: 2000, steps: 1200, batch_size: 2,
     lr_motion: 3.0e-4, pose_noise: [0.05, 0.05, 0.1, 0.02, 0.02, 0.02]}
  - {name: dense, kind: joint, data: synthdrive, train_clips: 2000, steps: 600, batch_size: 2,
     lr_depth: 3.0e-4, lr_motion: 5.0e-5, lr_decay_at: 0.7, gt_pose_fraction: 0.1}
  - {name: lidar, kind: joint, data: synthdrive-lidar, train_clips: 2000, steps: 400, batch_size: 2,
     lr_depth: 1.0e-4, lr_motion: 1.0e-5, gt_pose_fraction: 0.0, gt_depth_start: 0.5}
