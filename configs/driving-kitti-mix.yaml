# The driving model, part 3, from part 2 (--set init=PATH: weights/deepv2cd-driving, i.e. the
# SynthDrive model after configs/driving-kitti-lidar.yaml). Part 2's short real stage (400 steps,
# half real, half SynthDrive) brought the real drive's abs rel from 0.54 to 0.21 but SynthDrive's
# test split from 0.101 to 0.114: one slow drive pulls the depth network away from the rest. Part 3
# trains the depth network longer on both at once, most draws from 1500 dense SynthDrive clips and
# about one in six from the real drive (its 55 training clips counted 5 times: the stage's own
# plus repeat 4), at a lower rate cut by 5 after 70 % of the steps. The motion network stays as it
# is (lr_motion 0), for the reason given in configs/driving-kitti-lidar.yaml. Make the drive's
# poses first:
#   deepv2cd lidar-poses --root ../shared/data/real_kitti_traffic --out runs/kitti_poses
model: {preset: cpu}
seed: 6
optimizer: adam
precision: auto  # bf16 where the CPU or GPU has fast bf16, fp32 elsewhere; the record says which
grad_clip: 1.0
checkpoint_every: 100
val_every: 500
val_clips: 18
log_every: 50
threads: 1
stages:
  - {name: kitti-mix, kind: joint, mode: supervised, data: kitti-raw, root: ../shared/data/real_kitti_traffic,
     split_file: configs/splits/kitti_traffic_train.txt, val_split_file: configs/splits/kitti_traffic_val.txt,
     data_options: {poses_root: runs/kitti_poses, clamp_to_split: true},
     mix: [{data: synthdrive, train_clips: 1500},
           {data: kitti-raw, root: ../shared/data/real_kitti_traffic, split_file: configs/splits/kitti_traffic_train.txt,
            data_options: {poses_root: runs/kitti_poses, clamp_to_split: true}, repeat: 4}],
     steps: 1400, batch_size: 2, lr_depth: 1.0e-4, lr_motion: 0.0, lr_decay_at: 0.7, pose_grad_after: 1000000}
