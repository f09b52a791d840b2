# Issue 23, third step: the residual completer of configs/warmup_residual2_cpu.yaml (the
# default since 2026-12-21), trained on from its weights with "lit targets" and for more steps.
#   nohup .venv/bin/python -m training.run --config configs/warmup_residual_lit_cpu.yaml > runs/warmup_residual_lit.log 2>&1 &
# Re-running the same command resumes from the last checkpoint in runs/warmup_residual_lit/warmup
# (init_from is read only by a fresh run). What differs from warmup_residual2_cpu.yaml:
# - init_from models/texture_completer.pt: the default's trained head and coarse branch go on
#   training (the frozen transformer and decoder are the same weights);
# - mix [0.15, 0.05, 0.45, 0.35]: a fourth source, "lit_view" (training.texture.samples): the
#   render's ground-truth texture with the engine's own light baked into every texel (its
#   point and normal on the posed mesh, the key light's shadow map, the environment, the
#   metering gain and the camera's exposure, white balance and gamma), seen from its own view,
#   supervised on every seen texel and half of the others: targets in the lit colours a photo
#   shows, on the unseen side too. The pool is built with them (runs/pools/*_lit.npz);
# - a pool of the same 1200 renders of seed 0, with their lit textures;
# - lr 1e-3 (was 2e-3) with a short warm-up: it starts from a trained head;
# - steps / max_minutes: as many steps as ~75 minutes of one thread allow.
run_dir: runs/warmup_residual_lit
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
      mix: [0.15, 0.05, 0.45, 0.35]
      min_samples: 150
      max_samples: 6000
      supervise_fraction: 0.5
      color_prob: 0.7
      cell_holdout: 0.6
  train:
    steps: 3000
    batch_size: 8
    lr: 0.001
    warmup_steps: 50
    lambda_freq: 0.5
    threads: 1
    log_every: 20
    eval_every: 1000
    checkpoint_every: 100
    max_minutes: 75
    train_only: head,coarse
