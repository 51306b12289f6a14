# Fine-tuning the whole network from full weights on a small dataset of your own (tens of frames, e.g.
# from stow data import labelme): a few hundred steps at a lower learning rate than from scratch.
# Give the weights and the data on the command line (docs/own-data.md):
#   stow train --config configs/finetune-small.yaml --data MINE --out RUN \
#     train.init_weights=src/stow/pretrained/tabletop-cpu.safetensors [train.val_data=HELD_OUT]
# The model section must be the one the weights were trained with: here the CPU default's
# (configs/cpu-tabletop.yaml), which the shipped tabletop weights use.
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
  out: runs/finetune-small
  size: [320, 240]
  frames: 2  # frames sampled per step: 2 halves the cost of 4, and single-frame sequences repeat their frame
  batch_size: 1
  iterations: 300
  lr: 3.0e-5
  warmup_iters: 20
  lr_steps: [250]
  clip_grad_norm: 1.0
  checkpoint_every: 50
  eval_every: 100
  log_every: 10
