# Retraining the default completer (models/texture_completer.pt) on the most realistic renders
# (run 2026-12-15: NOT kept, worse on predicted meshes; numbers in models/MODEL_CARD.md)
# the engine has, with the loss moved to where its output survives the kept texels:
#   nohup .venv/bin/python -m training.run --config configs/warmup_retrain_cpu.yaml > runs/warmup_retrain2.log 2>&1 &
# Re-running the same command resumes from the last checkpoint in runs/warmup_retrain2/warmup
# (init_from is read only by a fresh run).
# Why each change (see models/MODEL_CARD.md, texture completer):
# - init_from: starts from the committed weights, so an hour of a shared CPU goes into the
#   new data and loss instead of re-learning the prior from random weights;
# - engine_preset "+framing": the realism work's full chain (training.synth.presets: photo
#   camera placements, forearm, seam fill, lighting, photo-like backgrounds, camera effects,
#   hands framed as in real photos),
#   so the "perturbed_gt" samples carry today's shading and image effects and the "view"
#   samples today's camera placements;
# - observed_weight 0.2: the service keeps the photo's texels where the samples are dense,
#   so there the completer's output is mostly replaced; they weigh 0.2 in the loss and
#   the unseen side and the blended border get the rest;
# - supervise_fraction 1.0: a procedural texture is known everywhere, so every texel of it
#   supervises (was 0.5): the unseen side, what the kept texels leave to the completer, gets
#   twice the signal per step;
# - max_samples 8000: "all visible texels" is about 7300-7600 samples on the bench;
# - lr 3e-4 for 700 steps, cosine to 2%: a first try at lr 1e-3 (1500 steps) took the
#   committed weights from held-out L1 4.49 to 5.53 (kept texels, all visible) at step 200
#   and could not anneal within the hour this CPU had; a gentler rate that ends annealed.
run_dir: runs/warmup_retrain2
seed: 1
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
  data:
    train_seed: 0
    train_count: 1200
    heldout_seed: 1000003
    heldout_count: 32
    pool_dir: runs/pools
    engine_preset: "+framing"   # the last of training.synth.presets.ABLATION at 12:15
    sampling:
      mix: [0.45, 0.15, 0.40]   # view (a), random (a), perturbed_gt (b)
      min_samples: 150
      max_samples: 8000
      supervise_fraction: 1.0
      color_prob: 0.7
      observed_weight: 0.2
  train:
    steps: 700
    batch_size: 16
    lr: 0.0003
    warmup_steps: 30
    lambda_freq: 0.5
    threads: 2
    log_every: 20
    eval_every: 350
    checkpoint_every: 100
    max_minutes: 40
