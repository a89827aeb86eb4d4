# The driving model, part 4, from part 3 (--set init=PATH: weights/deepv2cd-driving, the model after
# configs/driving-kitti-mix.yaml). Part 3 brought SynthDrive's test abs rel from 0.114 to 0.098 and
# was still improving at its end; part 4 goes on the same way (the same mix: dense SynthDrive, the
# real drive one draw in six; the motion network frozen), on other draws (seed), 1200 steps at the
# same rate, cut by 5 after 70 %.
# Make the drive's poses first:
#   deepv2cd lidar-poses --root ../shared/data/real_kitti_traffic --out runs/kitti_poses
model: {preset: cpu}
seed: 8
optimizer: adam
precision: auto  # bf16 where the CPU or GPU has fast bf16, fp32 elsewhere; the record says which
grad_clip: 1.0
checkpoint_every: 100
val_every: 500
val_clips: 18
log_every: 50
threads: 1
stages:
  - {name: kitti-mix-2, kind: joint, mode: supervised, data: kitti-raw, root: ../shared/data/real_kitti_traffic,
     split_file: configs/splits/kitti_traffic_train.txt, val_split_file: configs/splits/kitti_traffic_val.txt,
     data_options: {poses_root: runs/kitti_poses, clamp_to_split: true},
     mix: [{data: synthdrive, train_clips: 1500},
           {data: kitti-raw, root: ../shared/data/real_kitti_traffic, split_file: configs/splits/kitti_traffic_train.txt,
            data_options: {poses_root: runs/kitti_poses, clamp_to_split: true}, repeat: 4}],
     steps: 1200, batch_size: 2, lr_depth: 1.0e-4, lr_motion: 0.0, lr_decay_at: 0.7, pose_grad_after: 1000000}
