# The default keypoint regressor (front end's keypoints -> our hand), on a 2-core CPU:
#   nohup .venv/bin/python -m training.run --config configs/keypoints_cpu.yaml > runs/keypoints_cpu.log 2>&1 &
# Re-running the same command resumes from the last checkpoint in runs/keypoints_cpu/keypoints.
# The noise section is measured by `python -m training.keypoints.measure --renders 200`
# (summary statistics only; see MODEL_CARD.md, "keypoint regressor"):
# - sigma_2d, outlier_rate: the landmark network on the 18 annotated real hands of
#   realhands-dev given their boxes, per joint level (wrist, MCP/CMC, PIP, DIP, tip), per-axis
#   robust sigma in keypoint-box sides: 0.044 0.044 0.035 0.028 0.047; outliers (> 0.15 box)
#   0.29 0.33 0.05 0.06 0.06 -- the wrist/MCP outliers are mostly the annotators' joint
#   definitions (on renders' well-read hands they have none), so the rate is the fingers' 0.06.
# - world_*: on 44 well-read renders (median 2D error < 0.05 box) of 200, against our
#   asset's keypoints: PA-MPJPE 15.3 mm (13.9 after the definition offset), per-axis sigma
#   7.1 mm, scale ratio median 0.83 (10-90 %: 0.63-0.96, log std 0.17); their rotation
#   against the truth in the ray frame (the camera turned to the hand, what a crop sees):
#   median angle 22.8 deg (26.6 in the photo camera's frame), mean rotation vector
#   (9.8, -0.6, 0.1) deg, spread mostly out of the image plane: per-axis std (x, y, z)
#   26.5 26.2 3.9 deg, outlier-inflated; 19 deg per axis gives the measured median angle.
# - offset_mm: MediaPipe's keypoints minus our asset's, per OpenPose keypoint, hand frame
#   (asset axes: fingers +x, palm normal +y, thumb side +z), median over those 44 renders.
run_dir: runs/keypoints_cpu
seed: 0
stages: [keypoints]
keypoints:
  model:
    hidden: 512
    blocks: 4
    dropout: 0.0
    use_world: true
  data:
    asset: anny_right
    # What the pose prior's joint ranges are about: the asset's curled rest pose (this model's
    # data) or "straight" (the fit's bounds since 2026-12-24). Trained on "straight" it is a
    # better start on straight-finger hands, and the fit ends the same (MODEL_CARD.md).
    pose_neutral: rest
    camera:
      fov_scale: [0.7, 1.6]
      hand_fraction: [0.12, 0.6]
      egocentric_prob: 0.35
      target_frame: ray
    noise:
      sigma_2d: [0.044, 0.044, 0.035, 0.028, 0.047]
      hand_scale_log_std: 0.4
      outlier_rate: 0.06
      finger_outlier_rate: 0.03
      outlier_sigma: 0.12
      world_sigma_mm: 7.0
      world_rotation_deg_mean: [9.8, -0.6, 0.1]
      world_rotation_deg_std: [19.0, 19.0, 4.0]
      world_scale_mean: 0.83
      world_scale_log_std: 0.17
      clean_prob: 0.05
      offset_mm:
        - [5.5, 2.1, -1.2]
        - [-6.4, 6.0, -2.0]
        - [2.4, 2.1, -3.9]
        - [3.1, -5.1, -8.1]
        - [1.9, -15.6, -3.5]
        - [-2.3, 4.0, -5.4]
        - [-0.8, 0.6, -3.5]
        - [-0.0, 2.5, -3.7]
        - [-3.8, -0.2, -5.4]
        - [-1.3, 4.1, 1.4]
        - [3.5, -0.4, 1.0]
        - [1.5, -1.2, 0.3]
        - [2.8, 4.1, -1.8]
        - [1.3, 2.4, 3.6]
        - [0.9, 1.7, 3.8]
        - [1.2, 2.2, 0.8]
        - [-2.8, 2.5, 3.3]
        - [-5.2, -0.2, 7.7]
        - [-5.0, -2.8, 5.6]
        - [0.9, -1.2, 2.1]
        - [0.1, -3.0, 8.0]
    heldout_seed: 1000003
    heldout_count: 1000
  loss:
    keypoints_3d: 1.0
    keypoints_2d: 20.0
    rotations: 1.0
    global_orient: 1.0
    betas: 0.02
  train:
    steps: 10000
    batch_size: 256
    lr: 0.001
    warmup_steps: 200
    threads: 1
    log_every: 50
    eval_every: 500
    checkpoint_every: 500
    max_minutes: 40
