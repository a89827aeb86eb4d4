# The driving model, last part, from the last mix run (--set init=PATH: the model after the runs of
# configs/driving-kitti-mix-2.yaml and driving-kitti-mix-3.yaml; docs/training.md lists them).
# After the mix, sigma ranked the real drive's errors little better than the entropy (after three
# runs of part 4: AUSE 0.065 against 0.067): in the joint stages the head learns from the
# one-iteration training pass, while what it is asked to rank are the errors of the five-iteration
# inference, with predicted poses. This stage trains the uncertainty head alone on that inference
# (kind: uncertainty; both networks frozen, batch norms included), on the same mix (dense
# SynthDrive, the real drive's lidar one draw in six), so depth and poses do not change. DeepV2D
# has no uncertainty head: its baseline stops at the mix.
# Make the drive's poses first:
#   deepv2cd lidar-poses --root ../shared/data/real_kitti_traffic --out runs/kitti_poses
model: {preset: cpu}
seed: 10
optimizer: adam
precision: auto  # bf16 where the CPU or GPU has fast bf16, fp32 elsewhere; the record says which
grad_clip: 1.0
checkpoint_every: 100
val_every: 250
val_clips: 18
log_every: 50
threads: 1
stages:
  - {name: kitti-sigma, kind: uncertainty, data: kitti-raw, root: ../shared/data/real_kitti_traffic,
     split_file: configs/splits/kitti_traffic_train.txt, val_split_file: configs/splits/kitti_traffic_val.txt,
     data_options: {poses_root: runs/kitti_poses, clamp_to_split: true},
     mix: [{data: synthdrive, train_clips: 1500},
           {data: kitti-raw, root: ../shared/data/real_kitti_traffic, split_file: configs/splits/kitti_traffic_train.txt,
            data_options: {poses_root: runs/kitti_poses, clamp_to_split: true}, repeat: 4}],
     steps: 250, batch_size: 2, lr_depth: 1.0e-4, lr_decay_at: 0.7}
