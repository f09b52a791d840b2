# Issue 23's speed: the shipped completer with a leaner head and branches (8 channels, no
# coarse branch: the graph's second part 7.8 -> 4.7 ms untrained,
# bench/results/completer_parts.md), learnt by distillation from the shipped model.
# The transformer and decoder come from the shipped model, frozen; the head, far and
# surface branches start fresh (their shapes differ: `init_from` loads what matches) and
# learn the sparse targets and the shipped model's textures on the whole layout
# (`distill_from`, lambda_distill). Two threads; to be chosen on the renders (bench
# texture-real --renders 40 --render-seed 2323) against the shipped model.
# Result (2026-12-24): every row on the renders worse, (a) 15.58 -> 16.25, (c) +5%: not kept
# (bench/results/completer_parts.md, texture_real_lean_renders.md); resumed to step 5487,
# (a) 16.23 (texture_real_lean5487_renders.md): more steps do not close the gap.
#   nohup .venv/bin/python -m training.run --config configs/warmup_lean_head_cpu.yaml > runs/warmup_lean_head.log 2>&1 &
run_dir: runs/warmup_lean_head
seed: 2341
stages: [warmup]
warmup:
  init_from: models/texture_completer.pt
  distill_from: models/texture_completer.pt
  model:
    embed_exp: 6
    layers: 8
    heads: 4
    ffn_mult: 4
    fourier_sigma: 10.0
    decoder_channels: [96, 64, 32, 16, 8]
    attention: shared_kv
    fill: nearest
    head_channels: 8
    head_coarse: 0
    head_far: 8
    surface_fill: 8
    surface_size: 112
    surface_extend: true
    surface_blend: true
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
      uv_jitter: 0.5
      observed_weight: 1.0
      cell_holdout: 0.6
      cell_grid: [4, 8]
      cell_share: [0.2, 0.5]
  train:
    steps: 3000
    batch_size: 8
    lr: 0.001
    warmup_steps: 50
    lambda_freq: 0.5
    lambda_distill: 1.0
    threads: 2
    train_only: surface,surface_gate,head,far
    log_every: 50
    eval_every: 3000
    checkpoint_every: 200
    max_minutes: 55
