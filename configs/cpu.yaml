# The default regressor trained on this 2-core CPU: base -> finetune (H) -> evaluate, with
# the committed texture prior (models/texture_prior.pt, from configs/warmup_cpu.yaml)
# standing in for the warmup stage (add `warmup` to `stages` and set finetune.completer:
# warmup to retrain it, ~2 h more).
#   nohup .venv/bin/python -m training.run --config configs/cpu.yaml > runs/cpu.log 2>&1 &
# Re-running the same command resumes every unfinished stage from its last checkpoint
# (finished stages are skipped); `max_minutes` caps a stage (it checkpoints and stops).
# Measured here (default preset, 2 threads, the machine shared with other work): base
# 1.4-2.9 s/step at batch 16, i.e. 2000 steps in ~60 min; finetune with L_tex ~1 s/step at
# batch 8. Synthetic data is rendered on the fly by one DataLoader worker (~35 ms a hand);
# pre-rendered shards (`python -m training.synth --out DIR ...`, then
# `data: {source: shards, paths: [DIR]}`) take the rendering out of the loop.
run_dir: runs/cpu
seed: 0
stages: [base, finetune, evaluate]   # the committed completer (models/) stands in for warmup
base:
  model: {preset: default, asset: anny_right}
  data:
    source: synthetic
    seed: 0
    count: 50000
    augment: {scale_factor: 0.3, rot_factor: 30.0, rot_prob: 0.6, trans_factor: 0.02,
              color_scale: 0.2}
  # HaMeR's weights + our camera term (training.losses: from scratch, the 2D term alone
  # shrinks the hand and the scale never recovers in a CPU budget)
  loss: {keypoints_2d: 0.01, keypoints_3d: 0.05, global_orient: 0.001, hand_pose: 0.001,
         betas: 0.0005, camera: 0.05}
  train:
    steps: 2000
    batch_size: 16
    lr: 0.0005
    weight_decay: 0.0001
    warmup_steps: 100
    threads: 2
    num_workers: 1
    log_every: 20
    checkpoint_every: 100
    max_minutes: 80
warmup:   # the same section as configs/warmup_cpu.yaml (the paper's best completer, ~1.02M)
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
      mix: [0.45, 0.15, 0.40]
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
    max_minutes: 115
finetune:
  variant: H              # the paper's best; H&M, H&M* or control for the ablation
  init: base              # runs/cpu/base/regressor.pt
  completer: models/texture_prior.pt   # or `warmup` (runs/cpu/warmup/completer.pt)
  texture: {lambda_tex: 0.1, max_samples: 2000, erode: 1, soft_edges: true,
            completer_lr: 0.0001}
  data:
    source: synthetic
    seed: 0
    count: 50000
  # Tried (finetune.loss.betas=0.05, 100 x HaMeR's): the base shrinks the hand through the
  # size direction of the shape space (wrist-tip extent 6 cm predicted, 15-28 cm true); the
  # stronger betas term restored 13 cm but cost PA-MPJPE (21.4 -> 29.0 mm, PCK@0.10 equal),
  # so the committed model keeps HaMeR's weight (models/MODEL_CARD.md).
  loss: {keypoints_2d: 0.01, keypoints_3d: 0.05, global_orient: 0.001, hand_pose: 0.001,
         betas: 0.0005, camera: 0.05}
  train:
    steps: 800
    batch_size: 8
    lr: 0.0001
    weight_decay: 0.0001
    warmup_steps: 50
    threads: 2
    num_workers: 1
    log_every: 20
    checkpoint_every: 100
    max_minutes: 40
evaluate:
  regressor: finetune
  heldout_seed: 2000003   # no training stage uses it
  heldout_count: 500
  batch_size: 16
  threads: 2
