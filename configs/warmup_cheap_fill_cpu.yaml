# Issue 23's last clause (the completer stage no slower than the filing day's): the shipped
# model's branches retrained on a cheaper surface fill, 5 averaging steps and 30 extension
# steps instead of 20 and 50. The fill is numpy on one core beside the graph's first part;
# at the shipped steps it outlasts that part and shares its cores. In-process on the dev
# photos with their boxes (timing only, scratch), the completer stage p50 fell from 40.5 to
# 34.5 ms with the shipped graph fed this fill (10/20, 3/20 and 0/30 steps: 34.5-35.0 ms).
# Among those, 5/30 is the best fill alone on the 40 renders of seed 2323, (a): 17.20 (the
# shipped 20/50: 16.79; 10/20: 17.42; 3/20: 17.66; 0/30: 17.57). As
# configs/warmup_extended112_blend_cpu.yaml otherwise: from the shipped model, the surface
# branch, its blend weight, the head and its coarse and far branches trained; one thread.
#   nohup .venv/bin/python -m training.run --config configs/warmup_cheap_fill_cpu.yaml > runs/warmup_cheap_fill.log 2>&1 &
run_dir: runs/warmup_cheap_fill
seed: 2341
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
    surface_smoothing: 5
    surface_extension: 30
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
    max_minutes: 55
