# The shipped checkpoint: cpu preset on SynthDrive, dense supervision first, then the simulated
# lidar (the paper's sequential "K + VK" training of DeepV2cD*), sized for 2 CPU cores and about an
# hour. Adam instead of the paper's RMSProp: with a few thousand steps it reaches a usable model;
# configs/paper-vkitti2-kitti.yaml keeps DeepV2D's RMSProp schedule. As DeepV2D: the depth network
# always gets the predicted poses, the depth loss reaches the motion network after pose_grad_after
# steps (a quarter of the dense stage; at once in the later stages, which start from trained
# networks), the motion network gets ground-truth depth with probability min(1, 2 * 0.02^(t / T)),
# T = 0.8 * steps, and the initial poses are perturbed in every stage.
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
     lr_depth: 1.0e-3, lr_motion: 1.0e-4, pose_grad_after: 375}
  - {name: lidar, kind: joint, data: synthdrive-lidar, train_clips: 1000, steps: 400, batch_size: 2,
     lr_depth: 2.0e-4, lr_motion: 2.0e-5, pose_grad_after: 0}
