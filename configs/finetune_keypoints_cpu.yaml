# The paper's texture-guided fine-tuning on the keypoint regressor, one variant, this CPU:
#   nohup .venv/bin/python -m training.run --config configs/finetune_keypoints_cpu.yaml \
#       > runs/finetune_keypoints_cpu.log 2>&1 &
# finetune.variant=control|H|H&M|H&M* picks the variant (control: lambda_tex 0, same steps
# and batches); `python -m bench finetune --regressor keypoints` runs them all over seeds and
# scores them. The first run renders the training and held-out sets and reads them with the
# landmark network into finetune.keypoints.renders.folder (~0.1 s a render); re-running the
# command resumes from the last checkpoint.
run_dir: runs/finetune_keypoints_cpu
seed: 0
stages: [finetune]
finetune:
  regressor: keypoints
  variant: H
  completer: models/texture_prior.pt    # the committed warmed-up completer (the prior alone, MODEL_CARD.md)
  texture:
    # At the committed regressor, the L_base terms' gradient norm is ~250x L_tex's (median
    # over 8 training batches, bench finetune_keypoints' gradient_balance): 0.1, the image
    # regressor's value, would leave L_tex at 0.04% of the update; 50 puts it at ~20%.
    # Measured (bench/results/finetune_keypoints*.md, 3 seeds): at 50, H is below the control
    # on every engine (occluded PCK@0.10 -0.009 baseline, -0.021 +views, -0.052 +framing);
    # at 5 (+framing) it is level with it (+0.002 +- 0.002).
    lambda_tex: 50.0
    max_samples: 2000
    erode: 1
    soft_edges: true
    completer_lr: 0.0001
    camera_grad: false    # see training.photometric.predicted_camera_vertices
    # L_tex with free betas shrank the hand to 10% of its length in 250 steps (seed 0, lambda
    # 50), L_base's 2D term moving the camera closer to keep the keypoints in place
    shape_grad: false
  keypoints:
    init: models/keypoint_regressor.pt
    renders:
      folder: runs/finetune_keypoints
      preset: baseline
      seed: 0
      count: 1024
      heldout_seed: 2000003
      heldout_count: 256
      model_dir: models      # the front end's graphs
    loss:    # the keypoints stage's weights (configs/keypoints_cpu.yaml)
      keypoints_3d: 1.0
      keypoints_2d: 20.0
      rotations: 1.0
      global_orient: 1.0
      betas: 0.02
    train:
      steps: 250
      batch_size: 8
      lr: 0.0001
      warmup_steps: 20
      threads: 1
      log_every: 10
      eval_every: 100
      checkpoint_every: 100
