# The paper's configuration for the shelf (appendix "Training Details"; docs/method.md):
# ResNet-50, 100 queries, hidden 256, 8 heads, FFN 2048, 10 decoder blocks, batch 32 x 2 frames,
# 16k iterations at lr 1e-5 with x0.1 at 14k, AdamW 0.05, warm-up 300, clipping 0.01, AMP.
# The R50 ImageNet weights are a local torchvision file: model.backbone_weights=/path/resnet50.pth
model:
  backbone: resnet50
  hidden_dim: 256
  num_queries: 100
  nheads: 8
  dim_feedforward: 2048
  dec_layers: 10
  enc_layers: 6
  mask_dim: 256
  track_dim: 256
  multi_frame: true
loss:
  contrastive_weight: 0.0  # the public code turns it off for the shelf
  softmax_weight: 0.1
train:
  data: data/shelf-train
  val_data: data/shelf-test
  out: runs/paper-shelf
  size: [341, 256]  # short side 256 as the public code, for 4:3 frames
  frames: 2
  batch_size: 32
  iterations: 16000
  lr: 1.0e-5
  warmup_iters: 300
  lr_steps: [14000]
  clip_grad_norm: 0.01
  amp: true
  workers: 4
