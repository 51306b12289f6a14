# The CPU default: MobileNetV2 backbone, small transformer; trains on a laptop (docs/benchmarks.md).
# benchmarks/shipped_recipe.sh trains the shipped weights with this file on 1,000 realistic
# sequences; bfloat16 is used only where the CPU computes it natively (AMX, AVX-512 BF16).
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
  iterations: 20000
  lr: 1.0e-4
  warmup_iters: 300
  lr_steps: [18000]
  clip_grad_norm: 1.0
  checkpoint_every: 100
  keep_every: 2000
  eval_every: 2000
  cpu_bfloat16: true
