stage: warmup
seed: 0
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
data:
  train_seed: 0
  train_count: 1200
  heldout_seed: 1000003
  heldout_count: 32
  pool_dir: runs/pools
  sampling:
    mix:
    - 0.45
    - 0.15
    - 0.4
    min_samples: 150
    max_samples: 6000
    supervise_fraction: 0.5
    color_prob: 0.7
    uv_jitter: 0.5
  perturb:
    pose: 0.08
    orient: 0.05
    betas: 0.3
    translation: 0.004
    depth: 0.02
    scale: 0.03
train:
  steps: 3000
  batch_size: 16
  lr: 0.002
  weight_decay: 0.01
  warmup_steps: 200
  grad_clip: 1.0
  lambda_freq: 0.5
  threads: 2
  log_every: 20
  eval_every: 250
  checkpoint_every: 200
  keep_checkpoints: 3
  max_minutes: 55.0
