# The paper's DeepV2cD* schedule at full size: Virtual KITTI 2, then KITTI (Eigen train scenes).
# Stage 1 trains the motion network alone, then both networks jointly; batch sizes per process.
model: {preset: paper}
seed: 0
optimizer: rmsprop
checkpoint_every: 1000
val_every: 5000
device: auto
num_workers: 8
stages:
  - {name: motion-vk, kind: motion, data: vkitti2, root: data/vkitti2, steps: 6000, batch_size: 12}
  - {name: joint-vk, kind: joint, data: vkitti2, root: data/vkitti2, steps: 95000, batch_size: 3}
  - {name: joint-kitti, kind: joint, data: kitti-eigen-improved, root: data/kitti_raw, steps: 75000, batch_size: 3,
     gt_pose_fraction: 0.0}
