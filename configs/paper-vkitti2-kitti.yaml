# The paper's DeepV2cD* schedule at full size: Virtual KITTI 2, then KITTI (Eigen train scenes),
# (the paper's 5 + 15 epochs, batch 12 and 3, per process) with DeepV2D's training settings
# (cfgs/kitti.yaml and trainer.py).
# Stage 1 trains the motion network alone (its batch norm trained), lr 1e-4 halved every 5000
# steps; stage 2 trains both networks (motion batch norm frozen), lr 1e-3 / 1e-4, x0.2 at 80 %;
# the depth loss reaches the motion network after GT_POSE_ITERS = 10000 steps; the motion network
# gets ground-truth depth with probability min(1, 2 * 0.02^(t / (0.8 * steps))); initial poses
# perturbed by DELTA in both stages; TensorFlow's RMSProp; element-wise gradient clipping at 1;
# no L2 term (DeepV2D attaches its regularisers but never adds them to the loss).
# For DeepV2D's own KITTI networks (concatenated views, stacked pose regressor) set
# model: {preset: deepv2d-kitti}.
model: {preset: paper}
seed: 0
optimizer: rmsprop-tf
grad_clip: 1.0
weight_regularization: false
checkpoint_every: 1000
val_every: 5000
device: auto
# bf16 autocast on GPUs of compute capability >= 8.0 (tensor cores) and AMX CPUs, fp32 elsewhere; the
# Gauss-Newton solve, softmax, entropy, sigma and the losses stay fp32 either way (docs/model.md)
precision: auto
num_workers: 8
stages:
  - {name: motion-vk, kind: motion, data: vkitti2, root: data/vkitti2, steps: 6000, batch_size: 12,
     lr_motion: 1.0e-4, lr_decay: 0.5, lr_decay_every: 5000, motion_bn: train,
     pose_noise: [0.01, 0.01, 0.05, 0.005, 0.02, 0.005]}
  - {name: joint-vk, kind: joint, data: vkitti2, root: data/vkitti2, steps: 95000, batch_size: 3,
     lr_depth: 1.0e-3, lr_motion: 1.0e-4, lr_decay: 0.2, lr_decay_at: 0.8, pose_grad_after: 10000,
     motion_bn: frozen, pose_noise: [0.01, 0.01, 0.05, 0.005, 0.02, 0.005]}
  - {name: joint-kitti, kind: joint, data: kitti-eigen-improved, root: data/kitti_raw, steps: 75000, batch_size: 3,
     lr_depth: 1.0e-3, lr_motion: 1.0e-4, lr_decay: 0.2, lr_decay_at: 0.8, pose_grad_after: 0,
     motion_bn: frozen, pose_noise: [0.01, 0.01, 0.05, 0.005, 0.02, 0.005]}
