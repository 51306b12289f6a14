# The CPU default: MobileNetV2 backbone, small transformer; trains on a laptop (about 0.7 s per
# iteration on 2 cores, docs/benchmarks.md). The shipped weights came from this file after:
#   stow generate --scene tabletop --split train --sequences 60 --seed 0 --out data/tabletop-train
#   stow generate --scene tabletop --split test --sequences 12 --seed 0 --out data/tabletop-test
model:
  backbone: mobilenet_v2
  hidden_dim: 128
  num_queries: 30
  nheads: 4
  dim_feedforward: 512
  dec_layers: 4
  enc_layers: 1
  mask_dim: 64
  track_dim: 64
  multi_frame: true
loss:
  num_points: 4096
  contrastive_weight: 1.0
train:
  data: data/tabletop-train
  val_data: data/tabletop-test
  out: runs/cpu-tabletop
  size: [320, 240]
  frames: 4
  batch_size: 1
  iterations: 4000
  lr: 1.0e-4
  warmup_iters: 100
  lr_steps: [3500]
  clip_grad_norm: 1.0
  checkpoint_every: 100
  eval_every: 500
