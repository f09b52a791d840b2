"""handtex.draw: skeletons, boxes and polygons land where their pixel coordinates say."""

import numpy as np
from PIL import Image

from handtex.draw import FINGER_COLOURS, draw_box, draw_polygon, draw_skeleton
from handtex.skeleton import OPENPOSE_BONES


def test_openpose_bones_chain_each_finger_from_the_wrist():
    assert len(OPENPOSE_BONES) == 20
    assert [b for b in OPENPOSE_BONES if b[0] == 0] == [(0, 1), (0, 5), (0, 9), (0, 13), (0, 17)]
    for parent, child in OPENPOSE_BONES:
        assert child == parent + 1 or parent == 0  # a finger's joints are consecutive


def test_skeleton_draws_joints_in_finger_colours_and_bones_between():
    img = Image.new("RGB", (100, 100))
    kp = np.zeros((21, 2))
    kp[0] = (50, 90)
    for f in range(5):  # fingers fanned upwards, joints 15 px apart
        for j in range(4):
            kp[1 + 4 * f + j] = (10 + 20 * f, 70 - 15 * j)
    out = np.asarray(draw_skeleton(img, kp, radius=2))
    assert tuple(out[40, 10]) == FINGER_COLOURS[0]  # thumb joint 3 at (10, 40)
    assert tuple(out[70, 90]) == FINGER_COLOURS[4]  # pinky joint 1 at (90, 70)
    assert tuple(out[48, 30]) == (255, 255, 255)  # on the index bone between 55 and 40
    assert out[5, 50].sum() == 0  # nothing far from the hand
    kp[8] = np.nan  # index tip not annotated: neither it nor its bone is drawn
    out = np.asarray(draw_skeleton(Image.new("RGB", (100, 100)), kp, radius=2))
    assert out[25, 30].sum() == 0 and out[48, 30].sum() > 0


def test_box_and_polygon_outline_only():
    img = draw_box(Image.new("RGB", (60, 60)), (10, 20, 50, 40), (0, 255, 0), label="right")
    out = np.asarray(img)
    assert tuple(out[30, 10]) == (0, 255, 0) and tuple(out[30, 50]) == (0, 255, 0)
    assert out[30, 30].sum() == 0  # inside stays untouched
    assert out[10, 12].sum() > 0  # the label sits above the box
    corners = np.array([[30, 5], [55, 30], [30, 55], [5, 30]])
    out = np.asarray(draw_polygon(Image.new("RGB", (60, 60)), corners, (255, 0, 0), width=1))
    assert tuple(out[5, 30]) == (255, 0, 0) and tuple(out[30, 55]) == (255, 0, 0)
    assert out[30, 30].sum() == 0
