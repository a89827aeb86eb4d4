# The indoor model, part 5, from part 4 (--set init=PATH: the part-4 model, e.g.
# weights/deepv2cd-indoor). Part 4 brought the SynthRoom test rotation error from 2.8 to 2.3 degrees;
# part 5 goes on with the motion network alone on other clips (seed) at half part 4's rate and ends
# with the moving average of the weights (ema_decay), which on the driving model steadied the
# last runs. The depth network is not touched.
model: {preset: cpu-indoor}
seed: 6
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
  - {name: motion-5, kind: motion, data: synthroom, train_clips: 20000, steps: 4000, batch_size: 2,
     lr_motion: 5.0e-5, lr_decay_at: 0.7, ema_decay: 0.998}
