"""Camera placements people take hand photos from: the hand's palm, back or side, never the
cut at the wrist.

`photo_view` draws the hand's global rotation (axis-angle, camera frame) from a direction to
the camera in the hand's frame (the asset's: fingers +x, palm normal +y, thumb side +z) and an
in-image roll. The direction's angle to the finger axis keeps away from the forearm (behind
the wrist, where a photo would show the arm's cross-section) and from straight down the
fingers; its azimuth about the finger axis is uniform (palm, back, either side). The roll puts
the fingers mostly up in the image, as hands are usually held, sometimes anywhere. With
`egocentric_prob` it is the pose prior's egocentric view (one's own hand, dorsum to camera).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from handtex.pose_prior import sample_global_orient

# cos(angle) between the finger axis and the direction to the camera: -1 sees the wrist cut,
# +1 looks down the fingertips.
VIEW_COS_RANGE = (-0.35, 0.65)
UPRIGHT_PROB = 0.6  # fingers roughly up in the image, else any roll
UPRIGHT_ROLL_STD = np.radians(35.0)


def view_rotation(to_camera: np.ndarray, roll: float) -> np.ndarray:
    """(3, 3) rotation taking hand coordinates into the camera frame.

    Args:
        to_camera: (3,) unit direction from the hand to the camera, hand frame.
        roll: angle (radians) of the finger axis in the image, clockwise from straight up.
    """
    z_cam = -to_camera  # the camera looks along +z, at the hand
    fingers = np.array([1.0, 0.0, 0.0])
    up = fingers - z_cam * (fingers @ z_cam)  # fingers projected into the image plane
    up /= np.linalg.norm(up)
    # The camera's up turned one way about the viewing axis turns the picture the other way:
    # fingers `roll` clockwise on screen need the camera's up turned by -roll.
    up = Rotation.from_rotvec(z_cam * -roll).apply(up)
    y_cam = -up
    x_cam = np.cross(y_cam, z_cam)
    return np.stack([x_cam, y_cam, z_cam])  # rows: camera axes in hand coordinates


def photo_view(rng: np.random.Generator, egocentric_prob: float) -> np.ndarray:
    """Global rotation (3,) axis-angle of the hand in the camera frame (see the module)."""
    if rng.random() < egocentric_prob:
        return sample_global_orient(rng, egocentric_prob=1.0)
    c = rng.uniform(*VIEW_COS_RANGE)
    azimuth = rng.uniform(0.0, 2.0 * np.pi)
    s = np.sqrt(1.0 - c * c)
    to_camera = np.array([c, s * np.cos(azimuth), s * np.sin(azimuth)])
    if rng.random() < UPRIGHT_PROB:
        roll = rng.normal(0.0, UPRIGHT_ROLL_STD)
    else:
        roll = rng.uniform(-np.pi, np.pi)
    return Rotation.from_matrix(view_rotation(to_camera, roll)).as_rotvec()
