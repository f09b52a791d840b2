# Issue 23 (started 2026-12-24 at the end of the sixth session; resumed and stopped at step
# 1600 in the seventh: on the renders' (a) 16.765 against the shipped model's 16.777, no
# gain, not kept): the shipped surface-branch completer (configs/warmup_surface112_head_cpu.yaml)
# with every parameter trainable at a fifth of its learning rate, as
# warmup_residual_all4_cpu.yaml did for the model before it. Same data mix, one thread.
# To be chosen against the shipped model on the renders (bench texture-real --renders 40
# --render-seed 2323), then measured on the dev photos.
#   nohup .venv/bin/python -m training.run --config configs/warmup_surface112_all_cpu.yaml > runs/warmup_surface112_all.log 2>&1 &
run_dir: runs/warmup_surface112_all
seed: 2328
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
    surface_fill: 16
    surface_size: 112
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
    steps: 3000
    batch_size: 8
    lr: 0.0001
    warmup_steps: 50
    lambda_freq: 0.5
    threads: 1
    log_every: 50
    eval_every: 3000
    checkpoint_every: 200
    max_minutes: 120
