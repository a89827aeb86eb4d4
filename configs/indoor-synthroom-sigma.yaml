# The indoor model, part 5, from part 4 (--set init=PATH: weights/deepv2cd-indoor, the model after
# configs/indoor-synthroom-4.yaml). After part 4, sigma ranked SynthRoom's depth errors no better
# than a random order (test AUSE 0.105 against random's 0.105): its head last learnt in part 2's
# joint stage, from the one-iteration training pass and other poses, and parts 3-4 then changed
# the poses the depth network is given. This stage trains the uncertainty head alone on the
# errors of the model's own five-iteration inference (kind: uncertainty; both networks frozen,
# batch norms included), so depth and poses do not change. DeepV2D has no uncertainty head: its
# baseline stops at part 4.
model: {preset: cpu-indoor}
seed: 6
optimizer: adam
precision: auto  # bf16 where the CPU or GPU has fast bf16, fp32 elsewhere; the record says which
grad_clip: 1.0
checkpoint_every: 100
val_every: 250
val_clips: 16
log_every: 50
threads: 1
stages:
  - {name: sigma, kind: uncertainty, data: synthroom, train_clips: 20000, steps: 1000, batch_size: 2,
     lr_depth: 1.0e-4, lr_decay_at: 0.7}
