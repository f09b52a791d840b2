# Issue 23, the "scale" lever: the shipped far-branch completer (configs/warmup_residual_far2_cpu.yaml,
# 5700 head steps since the first warm-up's 1600) trained on for 10300 more head-only steps on
# its own data mix, one thread (the other core serves the session's other work): 16000 head
# steps in all, 10 x the first warm-up. Chosen against the shipped model on the renders
# (bench texture-real --renders 40 --render-seed 2323), then measured on the dev photos.
#   nohup .venv/bin/python -m training.run --config configs/warmup_residual_far3_cpu.yaml > runs/warmup_residual_far3.log 2>&1 &
run_dir: runs/warmup_residual_far3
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
    steps: 10300
    batch_size: 8
    lr: 0.0005
    warmup_steps: 50
    lambda_freq: 0.5
    threads: 1
    log_every: 50
    eval_every: 2500
    checkpoint_every: 200
    max_minutes: 88
    train_only: head,coarse,far
