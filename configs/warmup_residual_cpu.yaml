# The residual completer (issue 23): the paper's network corrects a nearest-texel fill of its
# samples, in per-hand normalised colours (training.texture.completer, `fill: nearest`),
# trained on the renders' own back-projected (lit) texels with whole UV cells held out.
#   nohup .venv/bin/python -m training.run --config configs/warmup_residual_cpu.yaml > runs/warmup_residual.log 2>&1 &
# Re-running the same command resumes from the last checkpoint in runs/warmup_residual/warmup
# (init_from is read only by a fresh run). Why each change (models/MODEL_CARD.md):
# - fill nearest: a fresh head outputs the nearest fill exactly, so the model starts where the
#   classical fills are on real photos and learns only what improves on them;
# - init_from + train_only head: the transformer and decoder are the previous default's,
#   frozen; only the residual head (5,939 parameters) is trained: on this shared CPU a step of
#   the whole network took 10-20 s, the head alone ~1.5 s;
# - mix 0.35 / 0.05 / 0.60: more of the "perturbed_gt" source, the renders' photo colours
#   back-projected through a misplaced mesh (lit skin, shadows, background at the edges:
#   what real photos give), supervised on every texel the render shows;
# - cell_holdout 0.6: inputs with whole UV cells missing, the targets keeping them (what
#   is unseen in a photo comes in patches);
# - engine_preset "+framing": the realism chain's renders (lights, cameras, backgrounds);
# - 1900 steps at batch 8, lr 2e-3: what an hour of one thread of this shared CPU gave
#   (1.2-2.4 s/step under load); the committed run was started with steps 2800 and resumed
#   at step 500 with 1900 so that its cosine decay ends inside the hour.
run_dir: runs/warmup_residual
seed: 23
stages: [warmup]
warmup:
  init_from: models/texture_prior.pt  # the previous default (what the run started from)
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
    steps: 1900
    batch_size: 8
    lr: 0.002
    warmup_steps: 100
    lambda_freq: 0.5
    threads: 1
    log_every: 20
    eval_every: 600
    checkpoint_every: 100
    max_minutes: 60
    train_only: head
