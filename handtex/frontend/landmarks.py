"""MediaPipe hand landmark network: its outputs carried from the crop to the image.

The network (`hand_landmark_full`) takes a 224 x 224 RGB crop (uint8 into our ONNX graph,
which scales to [0, 1] as hand_landmark_cpu.pbtxt's ImageToTensorCalculator does) and
returns, per crop:
- `landmarks` (21, 3): x, y in crop pixels, z a relative depth (wrist near 0) in crop
  pixels before MediaPipe's extra `normalize_z: 0.4` (TensorsToLandmarksCalculator);
- `presence` (): probability that a hand is in the crop; MediaPipe keeps a hand when it is
  above 0.5 (ThresholdingCalculator in hand_landmark_cpu.pbtxt);
- `handedness` (): the score of label 0, "Left", of handedness.txt (TensorsToClassification
  with binary_classification: label 1 "Right" gets 1 - score). MediaPipe's labels assume a
  mirrored selfie image (docs/solutions/hands.md: "If it is not the case, please swap the
  handedness output"), so for an ordinary, unmirrored crop the score is the probability of a
  *right* hand; for a crop that was mirrored it is the probability of a left hand in the
  photo (`right_hand_score`);
- `world_landmarks` (21, 3): metres, hand-centred, axes of the crop (x right, y down);
  WorldLandmarkProjectionCalculator turns x, y by the crop's rotation, z unchanged.
"""

from __future__ import annotations

import numpy as np

from handtex.camera import affine_det, invert_affine

LANDMARK_INPUT_SIZE = 224
NUM_LANDMARKS = 21
NORMALIZE_Z = 0.4  # TensorsToLandmarksCalculator's normalize_z, hand_landmark_cpu.pbtxt
PRESENCE_THRESHOLD = 0.5


def crop_scale(matrix: np.ndarray) -> float | np.ndarray:
    """Image pixels per crop pixel of an image->crop affine (2, 3) (geometric mean); an array
    for a stack of them (..., 2, 3)."""
    scale = 1.0 / np.sqrt(np.abs(affine_det(matrix)))
    return float(scale) if scale.ndim == 0 else scale


def landmarks_to_image(landmarks: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Crop landmarks (..., 21, 3) -> image landmarks (..., 21, 3) for one crop's matrix
    (2, 3), or for a batch of crops and their matrices (N, 21, 3) and (N, 2, 3).

    x, y go through the inverse of `matrix` (image -> crop, (2, 3)); z is scaled like x
    (LandmarkProjectionCalculator) and divided by NORMALIZE_Z, so it is in image pixels at
    MediaPipe's depth scale.
    """
    lm = np.asarray(landmarks, dtype=np.float64)
    inv = invert_affine(matrix)
    xy = lm[..., :2] @ inv[..., :2].swapaxes(-1, -2) + inv[..., None, :, 2]
    z = lm[..., 2:3] * (np.asarray(crop_scale(matrix))[..., None, None] / NORMALIZE_Z)
    return np.concatenate([xy, z], axis=-1)


def world_landmarks_to_image(world: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """World landmarks (..., 21, 3) in the crop's axes -> the image's axes, metres (one
    matrix (2, 3), or a batch as in `landmarks_to_image`).

    x, y turn by the crop's rotation and are un-mirrored when the crop was mirrored (the
    orthonormal part of the crop -> image map); z is unchanged.
    """
    w = np.asarray(world, dtype=np.float64)
    linear = invert_affine(matrix)[..., :2]
    linear = linear / np.sqrt(np.abs(affine_det(linear)))[..., None, None]
    return np.concatenate([w[..., :2] @ linear.swapaxes(-1, -2), w[..., 2:3]], axis=-1)


def is_mirrored(matrix: np.ndarray) -> bool:
    """Whether an image->crop affine (2, 3) mirrors (negative determinant)."""
    return bool(affine_det(matrix) < 0.0)


def right_hand_score(handedness, mirrored):
    """The network's handedness score(s) -> probability of a right hand in the photo.

    Unmirrored crop: the score itself (MediaPipe's "Left" assumes a selfie mirror, see the
    module docstring); mirrored crop: 1 - score. Works elementwise on arrays.
    """
    h = np.asarray(handedness, dtype=np.float64)
    return np.where(np.asarray(mirrored), 1.0 - h, h)
