# The indoor model, part 3, from part 2 (--set init=weights/deepv2cd-indoor-part-2, or the run
# folder of configs/indoor-synthroom-2.yaml). After part 2 the poses were still weak (SynthRoom
# test rotation error 4.3 degrees where identity poses score 5.6): part 3 trains the motion network
# alone for longer on the true depth, with the Gauss-Newton targets supervised (loss.target), then
# retrains the depth network on the poses the new motion network gives (lr_motion 0: the motion
# network stays as stage 1 left it, and the depth loss never reaches it).
model: {preset: cpu-indoor}
seed: 3
optimizer: adam
precision: bf16
grad_clip: 1.0
checkpoint_every: 100
val_every: 400
val_clips: 16
log_every: 50
threads: 1
loss: {target: 1.0}
stages:
  - {name: motion-3, kind: motion, data: synthroom, train_clips: 20000, steps: 4000, batch_size: 2,
     lr_motion: 2.0e-4}
  - {name: dense-3, kind: joint, data: synthroom, train_clips: 20000, steps: 1200, batch_size: 2,
     lr_depth: 1.0e-4, lr_motion: 0.0, pose_grad_after: 1000000}
