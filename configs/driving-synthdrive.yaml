# The driving model, part 1 of 2: SynthDrive at 96 x 320 (KITTI's aspect ratio), started from the
# 64 x 192 SynthDrive model (the networks are fully convolutional, so only the input size changes):
# dense ground truth ("VK"), then the simulated lidar ("K"), in bf16 on the matrix units.
# Part 2 is configs/driving-kitti-lidar.yaml / driving-kitti-semi.yaml on the real drive.
# init is the 64 x 192 model of configs/cpu-synthdrive.yaml, -lidar.yaml (twice) and -polish.yaml
# (docs/training.md); the DeepV2D baseline starts from its own and sets model.uncertainty_head=false.
#
# Not the shipped model's recipe: run without the motion stage below (dense + lidar only), the
# depth improved (SynthDrive test abs rel 0.101 after this and driving-synthdrive-2.yaml) but the
# poses did not survive the change of size (rotation error 0.44 -> 3.3 degrees, translation
# direction 3 -> 52 degrees): the motion network's residual flow and pose regressor are trained in
# pixels of one size. The motion stage re-trains them at 96 x 320 first and the depth loss reaches
# them only after pose_grad_after steps; this version has not been trained yet.
model: {preset: cpu, height: 96, width: 320}
init: runs/cpu-64x192/model
seed: 2
optimizer: adam
precision: auto  # bf16 where the hardware has fast bf16 (the recorded runs: AMX), fp32 elsewhere
grad_clip: 1.0
checkpoint_every: 50
val_every: 200
val_clips: 16
log_every: 20
threads: 1
stages:
  - {name: motion, kind: motion, data: synthdrive, train_clips: 1000, steps: 500, batch_size: 2,
     lr_motion: 1.0e-4}
  - {name: dense, kind: joint, data: synthdrive, train_clips: 1000, steps: 600, batch_size: 2,
     lr_depth: 3.0e-4, lr_motion: 3.0e-5, pose_grad_after: 300}
  - {name: lidar, kind: joint, data: synthdrive-lidar, train_clips: 1000, steps: 300, batch_size: 2,
     lr_depth: 1.0e-4, lr_motion: 1.0e-5, pose_grad_after: 0}
