# Issue 23, the control of configs/warmup_residual_lit_cpu.yaml: the default residual completer
# (configs/warmup_residual2_cpu.yaml) trained on from its weights for more steps, on its own
# data mix (no "lit_view" items); everything else as in warmup_residual_lit_cpu.yaml but 2000 steps (the time left), so the
# two runs differ in the lit targets and the length.
#   nohup .venv/bin/python -m training.run --config configs/warmup_residual_more_cpu.yaml > runs/warmup_residual_more.log 2>&1 &
run_dir: runs/warmup_residual_more
seed: 2323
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
    steps: 2000
    batch_size: 8
    lr: 0.001
    warmup_steps: 50
    lambda_freq: 0.5
    threads: 1
    log_every: 20
    eval_every: 1000
    checkpoint_every: 100
    max_minutes: 35
    train_only: head,coarse
