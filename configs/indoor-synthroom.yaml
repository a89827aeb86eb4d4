# The indoor model: cpu-indoor preset (96 x 128, 4:3, depth 0.2-10 m) on SynthRoom's hand-held
# clips, sized for 2 CPU cores and under an hour per model (two run side by side, one core each).
# It starts from the driving weights (--set init=weights/deepv2cd-driving, or deepv2d-driving with
# --set model.uncertainty_head=false for the baseline): the image encoders, the matching and the
# Flow-SE3 machinery carry over, and the depth hypotheses are not weights, so only what is specific
# to driving has to be unlearnt. Stage 1 trains the motion network alone on ground-truth depth
# (indoor motion is nothing like a car's: sideways, backwards, turning on the spot, standing
# still); stage 2 trains both networks together with dense depth, the depth loss reaching the
# motion network after 500 steps.
model: {preset: cpu-indoor}
init: weights/deepv2cd-driving
seed: 0
optimizer: adam
precision: auto  # bf16 where the hardware has fast bf16 (the recorded runs: AMX), fp32 elsewhere
grad_clip: 1.0
checkpoint_every: 100
val_every: 500
val_clips: 16
log_every: 20
threads: 1
stages:
  - {name: motion, kind: motion, data: synthroom, train_clips: 5000, steps: 1000, batch_size: 2,
     lr_motion: 3.0e-4}
  - {name: dense, kind: joint, data: synthroom, train_clips: 5000, steps: 3500, batch_size: 2,
     lr_depth: 5.0e-4, lr_motion: 1.0e-4, pose_grad_after: 500}
