# Smoke run of the whole pipeline, base -> warmup -> finetune -> evaluate (tiny models, a few
# steps, tiny data; well under 3 minutes on the 2-core CPU; run by tests/test_stages.py):
#   .venv/bin/python -m training.run --config configs/smoke.yaml
run_dir: runs/smoke
seed: 0
stages: [base, warmup, finetune, evaluate]
base:
  model: {preset: tiny}
  data: {count: 6, cache: true}
  train: {steps: 4, batch_size: 2, warmup_steps: 1, threads: 1, log_every: 2,
          checkpoint_every: 2}
warmup:   # as configs/warmup_smoke.yaml, fewer steps
  model:
    embed_exp: 4
    layers: 2
    heads: 2
    decoder_channels: [16, 16, 8, 8, 4]
  data:
    train_count: 3
    heldout_count: 1
    pool_dir: ""
    sampling: {min_samples: 50, max_samples: 300}
  train: {steps: 2, batch_size: 2, warmup_steps: 1, threads: 1, log_every: 1, eval_every: 2,
          checkpoint_every: 2}
finetune:
  variant: H              # H | H&M | H&M* | control
  init: base              # ../base/regressor.pt
  completer: warmup       # ../warmup/completer.pt (or a path, e.g. models/texture_completer.pt)
  texture: {lambda_tex: 0.1, max_samples: 300}
  data: {count: 6, cache: true}
  train: {steps: 3, batch_size: 2, warmup_steps: 1, threads: 1, log_every: 1,
          checkpoint_every: 3}
evaluate:
  regressor: finetune     # ../finetune/regressor.pt (or base, or a path)
  heldout_seed: 2000003   # no training stage uses it
  heldout_count: 4
  batch_size: 4
  threads: 1
