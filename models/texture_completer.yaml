stage: warmup
seed: 2341
init_from: models/texture_completer.pt
distill_from: ''
model:
  embed_exp: 6
  layers: 8
  heads: 4
  ffn_mult: 4
  fourier_sigma: 10.0
  fourier_seed: 0
  decoder_channels:
  - 96
  - 64
  - 32
  - 16
  - 8
  attention: shared_kv
  dropout: 0.0
  query_init: random
  fill: nearest
  head_channels: 16
  head_coarse: 16
  head_far: 16
  surface_fill: 16
  surface_size: 112
  surface_extend: true
  surface_blend: true
  surface_smoothing: 5
  surface_extension: 30
data:
  train_seed: 0
  train_count: 1200
  heldout_seed: 1000003
  heldout_count: 32
  pool_dir: runs/pools
  engine_preset: +framing
  sampling:
    mix:
    - 0.35
    - 0.05
    - 0.6
    min_samples: 150
    max_samples: 6000
    supervise_fraction: 0.5
    color_prob: 0.7
    uv_jitter: 0.5
    observed_weight: 1.0
    cell_holdout: 0.6
    cell_grid:
    - 4
    - 8
    cell_share:
    - 0.2
    - 0.5
  perturb:
    pose: 0.08
    orient: 0.05
    betas: 0.3
    translation: 0.004
    depth: 0.02
    scale: 0.03
train:
  steps: 3000
  batch_size: 8
  lr: 0.0005
  weight_decay: 0.01
  warmup_steps: 50
  grad_clip: 1.0
  lambda_freq: 0.5
  threads: 1
  log_every: 50
  eval_every: 3000
  checkpoint_every: 200
  keep_checkpoints: 3
  max_minutes: 55.0
  train_only: surface,surface_gate,head,coarse,far
  lambda_distill: 1.0
