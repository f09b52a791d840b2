# Issue 23, the whole network trained on: the shipped far-branch completer
# (configs/warmup_residual_far3_cpu.yaml, 16000 head-only steps over the frozen warm-up prior)
# with every parameter trainable (the transformer and decoder too) at a fifth of the head's
# learning rate, on the same data mix, one thread. Chosen against the shipped model on the
# renders (bench texture-real --renders 40 --render-seed 2323), then measured on the dev photos.
#   nohup .venv/bin/python -m training.run --config configs/warmup_residual_all4_cpu.yaml > runs/warmup_residual_all4.log 2>&1 &
run_dir: runs/warmup_residual_all4
seed: 2324
stages: [warmup]
warmup:
  init_from: models/texture_completer.pt
  model:
    embed_exp: 6
    layers: 8
    heads: 4
    ffn_mult: 4
    fourier_sigma: 10.0
    decoder_channels: [96, 64, 32, 16, 8]
    attention: shared_kv
    fill: nearest
    head_channels: 16
    head_coarse: 16
    head_far: 16
  data:
    train_seed: 0
    train_count: 1200
    heldout_seed: 1000003
    heldout_count: 32
    pool_dir: runs/pools
    engine_preset: "+framing"
    sampling:
      mix: [0.35, 0.05, 0.60]
      min_samples: 150
      max_samples: 6000
      supervise_fraction: 0.5
      color_prob: 0.7
      cell_holdout: 0.6
  train:
    steps: 6000
    batch_size: 8
    lr: 0.0001
    warmup_steps: 50
    lambda_freq: 0.5
    threads: 1
    log_every: 50
    eval_every: 2000
    checkpoint_every: 200
    max_minutes: 85
