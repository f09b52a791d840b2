# Smoke run of the warm-up stage (well under a minute on a 2-core CPU; used by
# tests/test_training_run.py): tiny pools, a tiny completer, a few steps.
run_dir: runs/warmup_smoke
seed: 0
stages: [warmup]
warmup:
  model:
    embed_exp: 4
    layers: 2
    heads: 2
    decoder_channels: [16, 16, 8, 8, 4]
  data:
    train_count: 4
    heldout_count: 2
    pool_dir: ""
    sampling:
      min_samples: 50
      max_samples: 300
  train:
    steps: 6
    batch_size: 2
    warmup_steps: 2
    log_every: 2
    eval_every: 3
    checkpoint_every: 3
    threads: 1
