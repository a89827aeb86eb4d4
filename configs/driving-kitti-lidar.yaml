# The driving model, part 2: real KITTI frames, lidar-supervised (the paper's K stage).
# Starts from a SynthDrive model of the same size (set init with --set init=PATH; the shipped
# weights/deepv2cd-driving started from the 64 x 192 SynthDrive model). The drive is
# ../shared/data/real_kitti_traffic (78 frames, no OXTS): first make its poses with
#   deepv2cd lidar-poses --root ../shared/data/real_kitti_traffic --out runs/kitti_poses
# Training clips use frames 0-54, validation clips frames 60-77; clip windows are clamped to their
# own range (clamp_to_split) so that no clip straddles the 5-frame gap. As many SynthDrive clips as
# real ones are mixed in (used the same way), so that one real drive does not make the model forget
# the rest of what it knows. The motion network is kept as it is (lr_motion 0, and the depth loss
# never reaches it): on this slow drive (a few centimetres per frame, a standstill at the end)
# training it on the lidar poses made its poses worse everywhere (demo clips, SynthDrive), while
# the depth network gains most from real images.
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
  - {name: kitti-lidar, kind: joint, mode: supervised, data: kitti-raw, root: ../shared/data/real_kitti_traffic,
     split_file: configs/splits/kitti_traffic_train.txt, val_split_file: configs/splits/kitti_traffic_val.txt,
     data_options: {poses_root: runs/kitti_poses, clamp_to_split: true},
     mix: [{data: synthdrive, train_clips: 55}],
     steps: 400, batch_size: 2, lr_depth: 1.0e-4, lr_motion: 0.0, pose_grad_after: 1000000}
