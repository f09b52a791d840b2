"""The pose prior lives in the numpy core (`handtex.pose_prior`), where the fit uses it too;
this module keeps the old import path working for training code."""

from handtex.pose_prior import (  # noqa: F401
    FINGER_LIMITS,
    PALM_NORMAL,
    THUMB_LIMITS,
    PosePrior,
    anatomical_frames,
    joint_limits,
    sample_betas,
    sample_global_orient,
)
