# The driving model, part 1 of 2: SynthDrive at 96 x 320 (KITTI's aspect ratio), started from the
# 64 x 192 SynthDrive model (the networks are fully convolutional, so only the input size changes):
# dense ground truth ("VK"), then the simulated lidar ("K"), in bf16 on the matrix units.
# Part 2 is configs/driving-kitti-lidar.yaml / driving-kitti-semi.yaml on the real drive.
# Set init with --set init=PATH (the DeepV2D baseline starts from its own 64 x 192 model and sets
# model.uncertainty_head=false).
model: {preset: cpu, height: 96, width: 320}
init: weights/deepv2cd-cpu-synthdrive
seed: 2
optimizer: adam
precision: bf16
grad_clip: 1.0
checkpoint_every: 50
val_every: 200
val_clips: 16
log_every: 20
threads: 1
stages:
  - {name: dense, kind: joint, data: synthdrive, train_clips: 1000, steps: 600, batch_size: 2,
     lr_depth: 3.0e-4, lr_motion: 3.0e-5, pose_grad_after: 0}
  - {name: lidar, kind: joint, data: synthdrive-lidar, train_clips: 1000, steps: 300, batch_size: 2,
     lr_depth: 1.0e-4, lr_motion: 1.0e-5, pose_grad_after: 0}
