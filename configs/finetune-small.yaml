# Fine-tuning the whole network from full weights on a small dataset of your own (tens of frames, e.g.
# from stow data import labelme): a few hundred steps at a lower learning rate than from scratch.
# Give the weights and the data on the command line (docs/own-data.md):
#   stow train --config configs/finetune-small.yaml --data MINE --out RUN \
#     train.init_weights=src/stow/pretrained/tabletop-rgb.safetensors [train.val_data=HELD_OUT]
# No model section: the network is stow's default, the CPU configuration, which the shipped tabletop
# weights use. For weights of another network, give its keys (model.hidden_dim=256 ...): train.init_weights
# refuses a network other than the file's and names the keys in which they differ.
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
