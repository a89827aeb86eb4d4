# The driving model, part 2: real KITTI frames, semi-supervised with the lidar poses and no depth (the paper's DeepV2cD*).
# Starts from a SynthDrive model of the same size (set init with --set init=PATH; the shipped
# weights/deepv2cd-driving started from the 64 x 192 SynthDrive model). The drive is
# ../shared/data/real_kitti_traffic (78 frames, no OXTS): first make its poses with
#   deepv2cd lidar-poses --root ../shared/data/real_kitti_traffic --out runs/kitti_poses
# Training clips use frames 0-54, validation clips frames 60-77; clip windows are clamped to their
# own range (clamp_to_split) so that no clip straddles the 5-frame gap. As many SynthDrive clips as
# real ones are mixed in (used the same way), so that one real drive does not make the model forget
# the rest of what it knows.
model: {preset: cpu}
seed: 3
optimizer: adam
precision: auto  # bf16 where the hardware has fast bf16 (the recorded runs: AMX), fp32 elsewhere
grad_clip: 1.0
checkpoint_every: 50
val_every: 100
val_clips: 18
log_every: 20
threads: 1
stages:
  - {name: kitti-semi, kind: joint, mode: semi, data: kitti-raw, root: ../shared/data/real_kitti_traffic,
     split_file: configs/splits/kitti_traffic_train.txt, val_split_file: configs/splits/kitti_traffic_val.txt,
     data_options: {poses_root: runs/kitti_poses, clamp_to_split: true},
     mix: [{data: synthdrive, train_clips: 55}],
     steps: 400, batch_size: 2, lr_depth: 1.0e-4, lr_motion: 2.0e-5, pose_grad_after: 0}
