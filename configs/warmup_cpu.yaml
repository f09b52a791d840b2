# The default completer, trained on a 2-core CPU in about an hour:
#   nohup .venv/bin/python -m training.run --config configs/warmup_cpu.yaml > runs/warmup_cpu.log 2>&1 &
# Re-running the same command resumes from the last checkpoint in runs/warmup_cpu/warmup.
# Model: the paper's best row (K = 8 layers, embedding exponent 6: d = 64), ~1.02M parameters.
run_dir: runs/warmup_cpu
seed: 0
stages: [warmup]
warmup:
  model:
    embed_exp: 6
    layers: 8
    heads: 4
    ffn_mult: 4
    fourier_sigma: 10.0
    decoder_channels: [96, 64, 32, 16, 8]
    attention: shared_kv
  data:
    train_seed: 0
    train_count: 1200
    heldout_seed: 1000003
    heldout_count: 32
    pool_dir: runs/pools
    sampling:
      mix: [0.45, 0.15, 0.40]   # view (a), random (a), perturbed_gt (b)
      min_samples: 150
      max_samples: 6000
      supervise_fraction: 0.5
      color_prob: 0.7
  train:
    steps: 3000
    batch_size: 16
    lr: 0.002
    warmup_steps: 200
    lambda_freq: 0.5
    threads: 2
    log_every: 20
    eval_every: 250
    checkpoint_every: 200
    max_minutes: 55
