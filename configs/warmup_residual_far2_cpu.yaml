# Issue 23: the far-branch completer (configs/warmup_residual_far_cpu.yaml, 2500 steps)
# trained on from its own weights (models/texture_completer.pt when this ran) for 1600 more
# head-only steps at half its learning rate, on both cores (11 minutes): 5700 head steps in
# all since the first warm-up's 1600 (3.6 x). Chosen on the renders (bench texture-real
# --renders 40 --render-seed 2323: every row a little better), then measured on the dev
# photos (models/MODEL_CARD.md).
#   nohup .venv/bin/python -m training.run --config configs/warmup_residual_far2_cpu.yaml > runs/warmup_residual_far2.log 2>&1 &
run_dir: runs/warmup_residual_far2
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
    steps: 1600
    batch_size: 8
    lr: 0.0005
    warmup_steps: 50
    lambda_freq: 0.5
    threads: 2
    log_every: 20
    eval_every: 800
    checkpoint_every: 100
    max_minutes: 14
    train_only: head,coarse,far
