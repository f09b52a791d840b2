# Issue 23: as configs/warmup_extended112_head_cpu.yaml (from the shipped model), with
# the surface branch's blend weight (CompleterConfig.surface_blend): the output's base moves
# towards the extended surface fill at full resolution where the branch says so. Its weight
# starts at zero. The branches and the head trained, as there; the transformer and decoder
# frozen; the same data mix, one thread.
# Chosen against the head run and the shipped model on the renders (bench texture-real
# --renders 40 --render-seed 2323), then measured on the dev photos.
#   nohup .venv/bin/python -m training.run --config configs/warmup_extended112_blend_cpu.yaml > runs/warmup_extended112_blend.log 2>&1 &
run_dir: runs/warmup_extended112_blend
seed: 2331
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
      cell_holdout: 0.6
  train:
    steps: 3000
    batch_size: 8
    lr: 0.0005
    warmup_steps: 50
    lambda_freq: 0.5
    threads: 1
    train_only: surface,surface_gate,head,coarse,far
    log_every: 50
    eval_every: 3000
    checkpoint_every: 200
    max_minutes: 60
