# An experiment, not part of the shipped recipe (benchmarks/results/driving.md has its row).
# From the part-3 driving model (--set init=weights/deepv2cd-driving), the motion network alone,
# fed the true depth, with its Gauss-Newton targets supervised (loss.target), as part 3 of the indoor
# recipe (configs/indoor-synthroom-3.yaml) did with success: on SynthDrive the motion network had had
# only 400 steps of its own, and its rotation error on the test split (0.44 degrees) was barely
# below identity poses' (0.50). The depth network is not touched.
# Result, 5000 steps: given the true depth the poses stayed as good (16 test clips: rotation 0.35 ->
# 0.33 degrees, translation direction 1.3 -> 2.8), but with the predicted depth (coupled inference)
# they broke (rotation 0.43 -> 4.5 degrees, direction 2.7 -> 27): trained on the true depth alone,
# the motion network unlearnt its tolerance of depth errors, which the joint stages had taught it
# by feeding it the predicted depth (gt_depth_decay_steps). Indoors the same stage helped; for the
# driving model, pose training belongs in joint stages, where the motion network sees both depths.
model: {preset: cpu}
seed: 7
optimizer: adam
precision: auto  # bf16 where the CPU or GPU has fast bf16, fp32 elsewhere; the record says which
grad_clip: 1.0
checkpoint_every: 100
val_every: 1000
val_clips: 16
log_every: 50
threads: 1
loss: {target: 1.0}
stages:
  - {name: motion-4, kind: motion, data: synthdrive, train_clips: 4000, steps: 5000, batch_size: 2,
     lr_motion: 1.0e-4, lr_decay_at: 0.7}
