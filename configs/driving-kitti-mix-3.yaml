# The driving model, part 5, from part 4 (--set init=PATH: the model after the four runs of
# configs/driving-kitti-mix-2.yaml, before its uncertainty stage). The same mix and rate as part 4,
# on other draws, and the stage ends with the moving average of its weights (ema_decay 0.998, a
# window of about 500 steps): the runs of part 4 ended 0.01-0.02 apart in abs rel on the real
# validation frames, the spread of a constant rate around a good region, which the average narrows.
# Make the drive's poses first:
#   deepv2cd lidar-poses --root ../shared/data/real_kitti_traffic --out runs/kitti_poses
model: {preset: cpu}
seed: 13
optimizer: adam
precision: auto  # bf16 where the CPU or GPU has fast bf16, fp32 elsewhere; the record says which
grad_clip: 1.0
checkpoint_every: 100
val_every: 500
val_clips: 18
log_every: 50
threads: 1
stages:
  - {name: kitti-mix-3, kind: joint, mode: supervised, data: kitti-raw, root: ../shared/data/real_kitti_traffic,
     split_file: configs/splits/kitti_traffic_train.txt, val_split_file: configs/splits/kitti_traffic_val.txt,
     data_options: {poses_root: runs/kitti_poses, clamp_to_split: true},
     mix: [{data: synthdrive, train_clips: 1500},
           {data: kitti-raw, root: ../shared/data/real_kitti_traffic, split_file: configs/splits/kitti_traffic_train.txt,
            data_options: {poses_root: runs/kitti_poses, clamp_to_split: true}, repeat: 4}],
     steps: 1200, batch_size: 2, lr_depth: 1.0e-4, lr_motion: 0.0, lr_decay_at: 0.7, pose_grad_after: 1000000,
     ema_decay: 0.998}
