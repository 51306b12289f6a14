# The CPU default for shelf bins: MobileNetV2 backbone, small transformer; trains on a laptop.
# benchmarks/shipped_recipe.sh trains the shipped shelf weights with this file on 1,000 realistic
# sequences, two frames of two sequences per step; bfloat16 only where the CPU computes it natively.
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
  contrastive_weight: 0.0
train:
  data: data/shelf-train
  val_data: data/shelf-test
  out: runs/cpu-shelf
  size: [320, 240]
  frames: 2
  batch_size: 2
  iterations: 12000
  lr: 1.0e-4
  warmup_iters: 300
  lr_steps: [10800]
  clip_grad_norm: 1.0
  checkpoint_every: 100
  keep_every: 2000
  eval_every: 2000
  cpu_bfloat16: true
