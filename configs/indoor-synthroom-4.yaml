# The indoor model, part 4, from part 3 (--set init=PATH: the part-3 model, e.g.
# weights/deepv2cd-indoor). Part 3 (the motion network alone with its Gauss-Newton targets
# supervised) brought the SynthRoom test rotation error from 4.3 to 2.8 degrees and was still
# improving when it stopped; part 4 goes on the same way at half its rate, on other clips (seed),
# with the rate cut by 5 after 70 % of the steps. The depth network is not touched.
model: {preset: cpu-indoor}
seed: 5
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
  - {name: motion-4, kind: motion, data: synthroom, train_clips: 20000, steps: 4000, batch_size: 2,
     lr_motion: 1.0e-4, lr_decay_at: 0.7}
