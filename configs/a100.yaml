# Paper-scale setup (documentation; needs GPUs, the MANO asset and HaMeR's data):
#   base on HaMeR's checkpoint and training shards, the paper's completer, H fine-tuning.
# Check it first, on the machine that will run it (inputs, device, one batch of data):
#   .venv/bin/python -m training.run --config configs/a100.yaml --check
# Single GPU:
#   .venv/bin/python -m training.run --config configs/a100.yaml
# 8 GPUs (HaMeR trained with 8 x batch 8), one node:
#   torchrun --nproc_per_node=8 -m training.run --config configs/a100.yaml
# batch_size is per GPU. Paths are placeholders: HaMeR's `_DATA/` (checkpoint), its
# webdataset training shards (hamer_training_data/dataset_tars) and evaluation `.npz`s
# (hamer_evaluation_data) with their image folders; a MANO asset built by
# `handtex.assets.build_mano` from MANO_RIGHT.pkl (the licence forbids shipping it).
# The paper fine-tunes HaMeR with its backbone frozen and its own training data and
# strategy; HaMeR's optimiser: AdamW, lr 1e-5, weight decay 1e-4, grad clip 1.
run_dir: runs/a100
seed: 0
stages: [base, warmup, finetune, evaluate]
base:
  # The base stage here only loads HaMeR (0 steps): the paper starts from HaMeR's weights.
  # Set steps > 0 to continue training it with HaMeR's losses on its shards.
  device: cuda
  model:
    preset: hamer-h
    asset: assets/mano_right.npz
    hamer_checkpoint: _DATA/hamer_ckpts/checkpoints/hamer.ckpt
  data:
    source: hamer
    paths: &hamer_train   # one glob per HaMeR training set (HaMeR samples them with weights)
      - hamer_training_data/dataset_tars/freihand-train/*.tar
      - hamer_training_data/dataset_tars/h2o3d-train/*.tar
      - hamer_training_data/dataset_tars/dex-train/*.tar
      - hamer_training_data/dataset_tars/interhand26m-train/*.tar
      - hamer_training_data/dataset_tars/coco-train/*.tar
      - hamer_training_data/dataset_tars/halpe-train/*.tar
      - hamer_training_data/dataset_tars/mpiinz-train/*.tar
      - hamer_training_data/dataset_tars/rhd-train/*.tar
      - hamer_training_data/dataset_tars/mtc-train/*.tar
      - hamer_training_data/dataset_tars/ho3d-train/*.tar
  loss: {keypoints_2d: 0.01, keypoints_3d: 0.05, global_orient: 0.001, hand_pose: 0.001,
         betas: 0.0005}
  train: {steps: 0, batch_size: 8, lr: 0.00001, weight_decay: 0.0001, threads: 8,
          num_workers: 8, log_every: 100, checkpoint_every: 2000}
warmup:   # the paper's best completer (K = 8, e = 6), trained longer and on more views
  model: {embed_exp: 6, layers: 8, heads: 4, decoder_channels: [96, 64, 32, 16, 8]}
  data: {train_count: 20000, heldout_count: 256, pool_dir: runs/pools}
  train: {steps: 100000, batch_size: 64, lr: 0.002, warmup_steps: 2000, threads: 8,
          eval_every: 2000, checkpoint_every: 2000}
finetune:
  device: cuda
  variant: H
  init: base
  completer: warmup
  texture: {lambda_tex: 0.1, max_samples: 4000, erode: 1, soft_edges: true}
  data:
    source: hamer
    paths: *hamer_train
  train: {steps: 100000, batch_size: 8, lr: 0.00001, weight_decay: 0.0001, warmup_steps: 0,
          threads: 8, num_workers: 8, log_every: 100, checkpoint_every: 2000}
evaluate:
  regressor: finetune
  heldout_count: 500
  npz:
    - {name: newdays, npz: hamer_evaluation_data/hint_newdays_test.npz, image_root: data/hint}
    - {name: visor, npz: hamer_evaluation_data/hint_visor_test.npz, image_root: data/hint}
    - {name: ego4d, npz: hamer_evaluation_data/hint_ego4d_test.npz, image_root: data/hint}
    - {name: freihand, npz: hamer_evaluation_data/freihand_test.npz, image_root: data/freihand}
  batch_size: 64
  threads: 8
