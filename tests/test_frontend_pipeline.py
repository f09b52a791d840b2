"""HandFrontEnd with fake networks: a painted synthetic hand that a fake landmark model reads.

The photo holds 21 colour-coded squares, one per keypoint. The fake landmark network finds
them in each crop (so it "sees" the rotation and the mirroring of the crop), reports
presence by how upright the hand stands in the crop and handedness by the crop's
chirality. The pipeline must hand back the painted keypoints in image pixels.
"""

import math

import numpy as np
import pytest

from handtex.camera import apply_affine, invert_affine, warp_crop
from handtex.frontend.anchors import ssd_anchors
from handtex.frontend.palm import PALM_INPUT_SIZE, letterbox_matrix
from handtex.frontend.pipeline import (
    FrontEndSettings,
    HandFrontEnd,
    detector_views,
    keypoints_in_crop,
)
from handtex.frontend.roi import landmarks_rotation

# An upright right hand (palm to the camera: thumb on the image's left), image pixels.
HAND = np.array(
    [[300, 330], [270, 310], [252, 290], [240, 270], [230, 252],  # wrist, thumb
     [280, 250], [276, 222], [274, 204], [272, 188],  # index
     [300, 246], [300, 216], [300, 196], [300, 178],  # middle
     [320, 250], [323, 222], [325, 204], [327, 190],  # ring
     [338, 258], [343, 236], [346, 222], [349, 210]],  # pinky
    dtype=float,
)  # fmt: skip
HALF = 2  # painted squares are 5 x 5 pixels


def paint(points: np.ndarray, shape=(480, 640)) -> tuple[np.ndarray, np.ndarray]:
    """The photo and the painted centres (21, 2): pixel centres, so at +0.5."""
    image = np.zeros((*shape, 3), np.uint8)
    cells = np.floor(points).astype(int)
    for j, (c, r) in enumerate(cells):
        image[r - HALF : r + HALF + 1, c - HALF : c + HALF + 1] = (10 + 10 * j, 255, 0)
    return image, cells + 0.5


def rotate(points, angle, pivot=(320, 240)):
    c, s = math.cos(angle), math.sin(angle)
    p = np.asarray(pivot, float)
    return (points - p) @ np.array([[c, -s], [s, c]]).T + p


class FakeLandmarks:
    def __init__(self):
        self.batches = []

    def __call__(self, images):
        assert images.dtype == np.uint8 and images.shape[1:] == (224, 224, 3)
        self.batches.append(len(images))
        n = len(images)
        out = dict(
            landmarks=np.zeros((n, 21, 3), np.float32),
            presence=np.zeros(n, np.float32),
            handedness=np.full(n, 0.5, np.float32),
            world_landmarks=np.zeros((n, 21, 3), np.float32),
        )
        for b, crop in enumerate(images):
            found = np.zeros((21, 2))
            ok = True
            for j in range(21):
                code = np.abs(crop[..., 0].astype(int) - (10 + 10 * j)) <= 1
                ys, xs = np.nonzero(code & (crop[..., 1] > 250) & (crop[..., 2] < 5))
                if len(xs) == 0:
                    ok = False
                    break
                found[j] = xs.mean() + 0.5, ys.mean() + 0.5
            if not ok:
                continue
            # Upright (wrist below the middle MCP) -> presence 1, sideways 0.5, upside down 0.
            up = found[9] - found[0]
            presence = 0.5 * (1.0 - up[1] / np.linalg.norm(up))
            thumb = found[4] - found[0]
            out["landmarks"][b, :, :2] = found
            out["landmarks"][b, :, 2] = 1.0
            out["presence"][b] = presence
            # A right hand, palm to the camera, has its thumb left of wrist -> middle MCP.
            out["handedness"][b] = 0.9 if up[0] * thumb[1] - up[1] * thumb[0] < 0 else 0.1
            out["world_landmarks"][b, 9] = [0.0, -0.1, 0.0]  # middle MCP 10 cm "up" the crop
        return out


class FakePalm:
    """Emits one detection on anchor `index`: a palm box and keypoints given in image px."""

    def __init__(self, image_size, boxes, keypoints, logits, index=(1000,)):
        m = letterbox_matrix(*image_size)
        self.raw = np.zeros((2016, 18), np.float32)
        self.logits = np.full(2016, -20.0, np.float32)
        anchors = ssd_anchors()
        for i, box, kp, logit in zip(index, boxes, keypoints, logits, strict=True):
            a = anchors[i, :2]
            corners = (np.reshape(box, (2, 2)) @ m[:, :2].T + m[:, 2]) / PALM_INPUT_SIZE
            kpn = (np.asarray(kp) @ m[:, :2].T + m[:, 2]) / PALM_INPUT_SIZE
            self.raw[i, :2] = (corners.mean(0) - a) * PALM_INPUT_SIZE
            self.raw[i, 2:4] = (corners[1] - corners[0]) * PALM_INPUT_SIZE
            self.raw[i, 4:] = ((kpn - a) * PALM_INPUT_SIZE).ravel()
            self.logits[i] = logit
        self.calls = 0

    def __call__(self, images):
        """The detection in the first view (the letterboxed photo) only."""
        assert images.dtype == np.uint8 and images.shape[1:] == (192, 192, 3)
        self.calls += 1
        self.batch = len(images)
        logits = np.full((len(images), 2016), -20.0, np.float32)
        logits[0] = self.logits
        return np.repeat(self.raw[None], len(images), axis=0), logits


def _palm_for(points):
    """A palm detection around the hand's palm: wrist, middle MCP as keypoints 0 and 2."""
    palm = points[[0, 1, 5, 9, 13, 17]]
    box = np.r_[palm.min(0), palm.max(0)]
    kp = np.zeros((7, 2))
    kp[:] = palm.mean(0)
    kp[0], kp[2] = points[0], points[9]
    return box, kp


@pytest.mark.parametrize("angle_deg", [0.0, 90.0, 200.0])
@pytest.mark.parametrize(
    "mirror_first,mirror_second", [(False, False), (True, False), (False, True)]
)
def test_landmarks_in_box_returns_the_painted_keypoints(angle_deg, mirror_first, mirror_second):
    image, pts = paint(rotate(HAND, math.radians(angle_deg)))
    fake = FakeLandmarks()
    settings = FrontEndSettings(
        box_scale=1.4,
        mirror_first_pass=mirror_first,
        box_second_passes=1,
        mirror_second_pass=mirror_second,
    )
    front = HandFrontEnd(None, fake, settings)
    bbox = np.r_[pts.min(0), pts.max(0)]
    hand = front.landmarks_in_box(image, bbox)
    np.testing.assert_allclose(hand.keypoints, pts, atol=1.0)
    # Two calls, batched: all first passes at once, then the second pass(es).
    assert fake.batches == [4 * (1 + mirror_first), 1 + mirror_second]
    assert hand.crops == settings.box_crops() == sum(fake.batches)
    # The second pass is upright from the keypoints: presence near 1, rotation matches.
    assert hand.presence > 0.95
    assert hand.rect.rotation == pytest.approx(landmarks_rotation(pts), abs=0.02)
    # Right hand whichever crop won, mirrored or not.
    assert hand.side == "right" and hand.right_score == pytest.approx(0.9)
    assert hand.handedness_score == pytest.approx(0.9)
    assert landmarks_rotation(keypoints_in_crop(hand)) == pytest.approx(0.0, abs=0.02)  # upright
    # World landmarks come back in the image's axes: "up the crop" = towards the fingers.
    direction = (pts[9] - pts[0]) / np.linalg.norm(pts[9] - pts[0])
    up = (pts[10] + (pts[6] + pts[14]) / 2) / 2 - pts[0]
    assert hand.world_landmarks[9, :2] @ (up / np.linalg.norm(up)) == pytest.approx(0.1, abs=0.01)
    assert hand.world_landmarks[9, :2] @ direction > 0.09
    np.testing.assert_allclose(hand.bbox, np.r_[pts.min(0), pts.max(0)], atol=1.0)


def test_landmarks_in_box_side_given_and_all_second_passes():
    image, _ = paint(HAND)
    fake = FakeLandmarks()
    front = HandFrontEnd(
        None,
        fake,
        FrontEndSettings(mirror_first_pass=True, box_second_passes=8, mirror_second_pass=False),
    )
    hand = front.landmarks_in_box(image, np.r_[HAND.min(0), HAND.max(0)], side="left")
    assert fake.batches == [8, 8] and hand.crops == 16
    # Every crop read is kept for the fit (first passes, then second), the winner among them.
    assert hand.crop_world.shape == (16, 21, 3) and hand.crop_presence.shape == (16,)
    assert hand.crop_landmarks.shape == (16, 21, 3)
    assert hand.presence == pytest.approx(hand.crop_presence[8:].max())
    assert any(np.allclose(w, hand.world_landmarks) for w in hand.crop_world[8:])
    assert hand.side == "left" and hand.handedness_score == pytest.approx(0.1)
    np.testing.assert_allclose(hand.keypoints, HAND + 0.5, atol=1.0)
    with pytest.raises(ValueError):
        front.landmarks_in_box(image, [0, 0, 10, 10], side="both")


def test_landmarks_in_box_first_pass_only_picks_the_upright_rotation():
    image, pts = paint(rotate(HAND, math.radians(90)))  # fingers to the right
    fake = FakeLandmarks()
    settings = FrontEndSettings(box_second_passes=0)
    hand = HandFrontEnd(None, fake, settings).landmarks_in_box(image, np.r_[pts.min(0), pts.max(0)])
    assert fake.batches == [4] and hand.crops == 4
    assert hand.rect.rotation == pytest.approx(math.pi / 2)  # the 90-degree crop stood it up
    np.testing.assert_allclose(hand.keypoints, pts, atol=1.0)


@pytest.mark.parametrize("angle_deg", [0.0, -60.0, 150.0])
def test_detect_hands_from_one_palm(angle_deg):
    image, pts = paint(rotate(HAND, math.radians(angle_deg)))
    box, kp = _palm_for(pts)
    palm = FakePalm((640, 480), [box], [kp], [3.0])
    fake = FakeLandmarks()
    front = HandFrontEnd(palm, fake)
    palms = front.detect_palms(image)
    assert len(palms) == 1 and palms.scores[0] == pytest.approx(1 / (1 + math.exp(-3.0)))
    np.testing.assert_allclose(palms.boxes[0], box, atol=1e-3)
    np.testing.assert_allclose(palms.keypoints[0, [0, 2]], kp[[0, 2]], atol=1e-3)
    hands = front.detect_hands(image)
    assert palm.calls == 2 and fake.batches == [1, 2]  # second pass: plain and mirrored
    assert len(hands) == 1
    h = hands[0]
    np.testing.assert_allclose(h.keypoints, pts, atol=1.0)
    assert h.side == "right" and h.presence > 0.95
    np.testing.assert_allclose(h.detection_box, box, atol=1e-3)
    assert h.detection_score == pytest.approx(palms.scores[0])
    assert h.crop_world.shape == (3, 21, 3)  # the palm's first pass and both second passes


def test_detect_hands_merges_duplicates_and_drops_absent_hands():
    image, _ = paint(HAND)
    box, kp = _palm_for(HAND)
    far_box = np.array([500.0, 20.0, 560.0, 80.0])  # empty corner: presence 0
    far_kp = np.tile([530.0, 50.0], (7, 1))
    far_kp[2] = [530.0, 30.0]
    # Two anchors on the same palm (the second box twice as big: IoU 0.25 survives NMS) and
    # one on nothing.
    shifted = box + np.r_[box[:2] - box[2:], box[2:] - box[:2]] / 2
    palm = FakePalm(
        (640, 480),
        [box, shifted, far_box],
        [kp, kp, far_kp],
        [4.0, 2.0, 5.0],
        index=(1000, 1500, 10),
    )
    fake = FakeLandmarks()
    hands = HandFrontEnd(palm, fake).detect_hands(image)
    assert fake.batches == [3, 6]
    assert len(hands) == 1
    np.testing.assert_allclose(hands[0].keypoints, HAND + 0.5, atol=1.0)


def test_detect_hands_nothing_found():
    palm = FakePalm((640, 480), [], [], [], index=())
    fake = FakeLandmarks()
    assert HandFrontEnd(palm, fake).detect_hands(paint(HAND)[0]) == []
    assert fake.batches == []


def test_detect_without_palm_model():
    with pytest.raises(ValueError):
        HandFrontEnd(None, FakeLandmarks()).detect_hands(paint(HAND)[0])


def test_settings_crop_counts():
    s = FrontEndSettings()  # the default: 4 rotations, best one upright plain and mirrored
    assert (s.box_first_pass_crops(), s.box_second_pass_crops(), s.box_crops()) == (4, 2, 6)
    s = FrontEndSettings(mirror_first_pass=True, box_second_passes=2)
    assert (s.box_first_pass_crops(), s.box_crops()) == (8, 12)
    s = FrontEndSettings(mirror_first_pass=True, box_second_passes=20, mirror_second_pass=False)
    assert s.box_crops() == 16
    inv = invert_affine(letterbox_matrix(640, 480))
    assert inv[0, 0] == pytest.approx(640 / 192)


def test_detector_views():
    full, mirrored, *tiles = detector_views(640, 480, mirror=True, tiles=2)
    np.testing.assert_allclose(full, letterbox_matrix(640, 480))
    np.testing.assert_allclose(apply_affine(mirrored, np.array([[0.0, 240.0]])), [[192, 96]])
    # 2 x 2 tiles of side 0.75 x 640 = 480 over the letterboxed 640 x 640 square.
    assert len(tiles) == 4
    np.testing.assert_allclose(
        apply_affine(tiles[0], np.array([[0.0, -80], [480, 400]])), [[0, 0], [192, 192]]
    )  # noqa: E501
    np.testing.assert_allclose(apply_affine(tiles[3], np.array([[160.0, 80]])), [[0, 0]])
    assert len(detector_views(640, 480)) == 1


@pytest.mark.parametrize("shape", [(480, 640), (333, 517), (1000, 700), (64, 64)])
def test_the_mirrored_detector_view_is_the_letterboxed_view_flipped(shape):
    # detect_palms flips the first view instead of warping the photo again for the second.
    image = np.random.default_rng(shape[0]).integers(0, 256, (*shape, 3), dtype=np.uint8)
    full, mirrored = detector_views(shape[1], shape[0], mirror=True)
    np.testing.assert_array_equal(
        warp_crop(image, mirrored, PALM_INPUT_SIZE),
        warp_crop(image, full, PALM_INPUT_SIZE)[:, ::-1],
    )


def test_detect_hands_with_all_views_in_one_call_and_a_pil_photo():
    from PIL import Image

    image, pts = paint(HAND)
    box, kp = _palm_for(pts)
    palm = FakePalm((640, 480), [box], [kp], [3.0])
    front = HandFrontEnd(
        palm, FakeLandmarks(), FrontEndSettings(detector_mirror=True, detector_tiles=2)
    )
    hands = front.detect_hands(Image.fromarray(image))
    assert palm.calls == 1 and palm.batch == 6
    assert len(hands) == 1
    np.testing.assert_allclose(hands[0].keypoints, pts, atol=1.0)
