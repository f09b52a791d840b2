"""HandFrontEnd with fake networks: a painted synthetic hand that a fake landmark model reads.

The photo holds 21 colour-coded squares, one per keypoint. The fake landmark network finds
them in each crop (so it "sees" the rotation and the mirroring of the crop), reports
presence by how upright the hand stands in the crop and handedness by the crop's
chirality. The pipeline must hand back the painted keypoints in image pixels.
"""

import dataclasses
import math

import numpy as np
import pytest

from handtex.camera import apply_affine, invert_affine, warp_crop
from handtex.frontend.anchors import ssd_anchors
from handtex.frontend.palm import PALM_INPUT_SIZE, PalmDetections, letterbox_matrix
from handtex.frontend.pipeline import (
    FrontEndSettings,
    Hand,
    HandFrontEnd,
    detector_views,
    keypoints_in_crop,
    same_hand,
    tile_side,
    tile_views,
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
# MediaPipe's chain: the whole photo only (FakePalm answers in the letterboxed view alone).
WHOLE_PHOTO = FrontEndSettings(tiling="never")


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
    front = HandFrontEnd(palm, fake, WHOLE_PHOTO)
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


def test_without_the_first_pass_the_palm_rect_is_cropped_plain_and_mirrored_once():
    image, pts = paint(rotate(HAND, math.radians(-60.0)))
    box, kp = _palm_for(pts)
    palm = FakePalm((640, 480), [box], [kp], [3.0])
    fake = FakeLandmarks()
    front = HandFrontEnd(palm, fake, dataclasses.replace(WHOLE_PHOTO, rect_first_pass=False))
    hands = front.detect_hands(image)
    assert fake.batches == [2]  # one call: the palm's rect, plain and mirrored
    assert len(hands) == 1 and hands[0].crops == 2 and hands[0].crop_world.shape == (2, 21, 3)
    np.testing.assert_allclose(hands[0].keypoints, pts, atol=1.0)
    # the same with one hand wanted: no first pass to rank the palms by
    fake = FakeLandmarks()
    assert len(front.__class__(palm, fake, front.settings).detect_hands(image, wanted=1)) == 1
    assert fake.batches == [2]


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
    hands = HandFrontEnd(palm, fake, WHOLE_PHOTO).detect_hands(image)
    assert fake.batches == [3, 6]
    assert len(hands) == 1
    np.testing.assert_allclose(hands[0].keypoints, HAND + 0.5, atol=1.0)


def test_one_hand_wanted_gives_the_second_pass_to_the_most_present_palm_first():
    image, _ = paint(HAND)
    box, kp = _palm_for(HAND)
    far_box = np.array([500.0, 20.0, 560.0, 80.0])  # empty corner: presence 0
    far_kp = np.tile([530.0, 50.0], (7, 1))
    far_kp[2] = [530.0, 30.0]
    # The empty corner scores higher at the detector; the first pass ranks it below the hand.
    palm = FakePalm((640, 480), [far_box, box], [far_kp, kp], [5.0, 2.0], index=(10, 1000))
    fake = FakeLandmarks()
    hands = HandFrontEnd(palm, fake, WHOLE_PHOTO).detect_hands(image, wanted=1)
    assert fake.batches == [2, 2]  # both palms' first passes, then the hand's second pass
    assert len(hands) == 1
    np.testing.assert_allclose(hands[0].keypoints, HAND + 0.5, atol=1.0)
    # every hand wanted (the default): every palm's second pass, in one call
    fake = FakeLandmarks()
    assert len(HandFrontEnd(palm, fake, WHOLE_PHOTO).detect_hands(image)) == 1
    assert fake.batches == [2, 4]


def test_the_other_palms_get_their_second_pass_when_the_best_first_pass_was_not_a_hand():
    image, _ = paint(HAND)
    box, kp = _palm_for(HAND)
    far_box = np.array([500.0, 20.0, 560.0, 80.0])
    far_kp = np.tile([530.0, 50.0], (7, 1))
    far_kp[2] = [530.0, 30.0]
    palms = PalmDetections(np.stack([box, far_box]), np.stack([kp, far_kp]), np.array([0.9, 0.8]))
    fake, calls = FakeLandmarks(), []

    def first_pass_fooled(images):
        """The first pass reads the empty corner as more present than the hand."""
        out = fake(images)
        calls.append(len(images))
        if len(calls) == 1:
            out["presence"][:] = [0.6, 1.0]
        return out

    front = HandFrontEnd(None, first_pass_fooled, WHOLE_PHOTO)
    hands = front.hands_from_palms(image, palms, wanted=1)
    assert calls == [2, 2, 2]  # first passes; the corner's second pass; then the hand's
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
    full, mirrored = detector_views(640, 480, mirror=True)
    np.testing.assert_allclose(full, letterbox_matrix(640, 480))
    np.testing.assert_allclose(apply_affine(mirrored, np.array([[0.0, 240.0]])), [[192, 96]])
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
    front = HandFrontEnd(palm, FakeLandmarks(), FrontEndSettings(detector_mirror=True))
    hands = front.detect_hands(Image.fromarray(image), wanted=1)  # wanted: no tile passes
    assert palm.calls == 1 and palm.batch == 2
    assert len(hands) == 1
    np.testing.assert_allclose(hands[0].keypoints, pts, atol=1.0)


# -- tiles: a fake detector that sees the painted palm in whatever view it is given ----------

PALM_POINTS = [0, 1, 5, 9, 13, 17]  # wrist, thumb CMC, the four MCPs


def paint_big(points, shape, half):
    """`paint` with squares of side 2 * half + 1 on a photo of `shape`."""
    image = np.zeros((*shape, 3), np.uint8)
    cells = np.floor(points).astype(int)
    for j, (c, r) in enumerate(cells):
        image[r - half : r + half + 1, c - half : c + half + 1] = (10 + 10 * j, 255, 0)
    return image, cells + 0.5


class SeeingPalm:
    """A palm detector that finds the painted palm in each view by its colour code (red /
    green survives the views' blurring onto black) and, like the real one, misses palms
    smaller than `min_palm` input pixels (wrist to middle MCP). Records each call's batch."""

    def __init__(self, min_palm=12.0):
        self.min_palm, self.batches = min_palm, []
        self.anchor = ssd_anchors()[1000, :2]

    def __call__(self, images):
        self.batches.append(len(images))
        raw = np.zeros((len(images), 2016, 18), np.float32)
        logits = np.full((len(images), 2016), -20.0, np.float32)
        for b, view in enumerate(images):
            r, g, blue = (view[..., c].astype(float) for c in range(3))
            code = 255.0 * r / np.maximum(g, 1.0)
            found = []
            for j in PALM_POINTS:
                ys, xs = np.nonzero((g > 100) & (blue < 30) & (np.abs(code - (10 + 10 * j)) <= 3))
                if len(xs) == 0:
                    break
                found.append([xs.mean() + 0.5, ys.mean() + 0.5])
            if len(found) < len(PALM_POINTS):
                continue
            found = np.array(found)
            if np.linalg.norm(found[3] - found[0]) < self.min_palm:
                continue
            box = np.r_[found.min(0), found.max(0)] / PALM_INPUT_SIZE
            kp = np.tile(found.mean(0), (7, 1))
            kp[0], kp[2] = found[0], found[3]
            raw[b, 1000, :2] = ((box[:2] + box[2:]) / 2 - self.anchor) * PALM_INPUT_SIZE
            raw[b, 1000, 2:4] = (box[2:] - box[:2]) * PALM_INPUT_SIZE
            raw[b, 1000, 4:] = (kp - self.anchor * PALM_INPUT_SIZE).ravel()
            logits[b, 1000] = 3.0
        return raw, logits


def test_tile_views_cover_the_photo_with_overlapping_squares():
    # 3 x 3 on a square photo: tiles of half its side every quarter side.
    views = tile_views(800, 800, 3)
    assert len(views) == 9 and tile_side(800, 800, 3) == 400
    corners = [apply_affine(invert_affine(v), np.array([[0.0, 0.0]]))[0] for v in views]
    np.testing.assert_allclose(corners[:3], [[0, 0], [200, 0], [400, 0]])
    np.testing.assert_allclose(corners[-1], [400, 400])
    np.testing.assert_allclose(apply_affine(views[4], np.array([[600.0, 600]])), [[192, 192]])
    # A wide photo keeps the stride along its short side: 3 x 2 tiles, not 3 x 3 over padding.
    wide = tile_views(1920, 1080, 3)
    corners = np.array([apply_affine(invert_affine(v), np.array([[0.0, 0.0]]))[0] for v in wide])
    assert len(wide) == 6
    np.testing.assert_allclose(sorted(set(corners[:, 1])), [0, 1080 - 960])
    # 2 x 2 there: tiles taller than the photo, one row, centred.
    two = tile_views(1920, 1080, 2)
    assert len(two) == 2
    np.testing.assert_allclose(
        apply_affine(invert_affine(two[0]), np.array([[0.0, 0]])), [[0, -180]]
    )
    # Every pixel of the photo is in some tile.
    for w, h, n in [(1920, 1080, 3), (1920, 1080, 2), (333, 517, 3), (640, 480, 2)]:
        ys, xs = np.mgrid[0:h:7, 0:w:7]
        pts = np.c_[xs.ravel(), ys.ravel()] + 0.5
        inside = np.zeros(len(pts), bool)
        for v in tile_views(w, h, n):
            q = apply_affine(v, pts)
            inside |= np.all((q >= 0) & (q <= PALM_INPUT_SIZE), axis=1)
        assert inside.all()


def test_detector_passes_follow_the_tiling_setting_and_the_photo_size():
    def names(settings, w, h):
        return [p.name for p in HandFrontEnd(None, FakeLandmarks(), settings).detector_passes(w, h)]

    auto = FrontEndSettings()
    assert names(auto, 640, 480) == ["photo", "tiles 2x2", "tiles 3x3"]
    assert names(auto, 300, 300) == ["photo", "tiles 2x2"]  # 3 x 3 tiles: 150 px < 192
    assert names(auto, 224, 224) == ["photo"]  # tiles would only upsample the photo
    assert names(FrontEndSettings(tiling="always"), 224, 224) == ["photo", "tiles 2x2", "tiles 3x3"]
    assert names(FrontEndSettings(tiling="never"), 4000, 3000) == ["photo"]
    assert names(FrontEndSettings(detector_tiles=(4,)), 4000, 3000) == ["photo", "tiles 4x4"]


@pytest.mark.parametrize(
    "bad", [dict(tiling="sometimes"), dict(detector_tiles=(1,)), dict(max_hands=0)]
)
def test_settings_refuse_bad_tiling(bad):
    with pytest.raises(ValueError):
        FrontEndSettings(**bad)


def _small_hand():
    """A 1920 x 1440 photo with one hand whose palm is 84 px (wrist to middle MCP): 8 px in
    the whole photo's 192 px view, 11 px in a 2 x 2 tile, 17 px in a 3 x 3 tile."""
    points = HAND + np.array([900.0, 500.0])  # inside one 3 x 3 tile and one 2 x 2 tile
    return paint_big(points, (1440, 1920), half=4)


def test_a_small_hand_is_found_by_the_tiles_alone():
    image, pts = _small_hand()
    palm, fake = SeeingPalm(), FakeLandmarks()
    hands = HandFrontEnd(palm, fake).detect_hands(image)
    # One call per pass: the photo, 2 tiles of 1440 px (one row), 3 x 2 tiles of 960 px.
    assert palm.batches == [1, 2, 6]
    assert len(hands) == 1 and hands[0].detector_pass == "tiles 3x3"
    np.testing.assert_allclose(hands[0].keypoints, pts, atol=1.5)
    # The hand lies in two overlapping 3 x 3 tiles: their palms merged into one candidate
    # (1 + 2 landmark crops).
    assert fake.batches == [1, 2]
    # MediaPipe's chain never sees it.
    palm = SeeingPalm()
    assert HandFrontEnd(palm, FakeLandmarks(), WHOLE_PHOTO).detect_hands(image) == []
    assert palm.batches == [1]


def test_tiles_stop_once_enough_hands_are_found():
    # A hand with a 168 px palm: 25 px in the whole photo's view, which finds it.
    image, pts = paint_big((HAND - HAND.mean(0)) * 2.0 + [640.0, 480.0], (960, 1280), half=4)
    palm, fake = SeeingPalm(), FakeLandmarks()
    front = HandFrontEnd(palm, fake)
    hands = front.detect_hands(image, wanted=1)
    assert palm.batches == [1] and len(hands) == 1 and hands[0].detector_pass == "photo"
    # Wanting more hands than found runs the tiles; the tiles see that palm again, and a palm
    # already cropped gets no more crops.
    palm.batches, fake.batches = [], []
    hands = front.detect_hands(image)
    assert palm.batches == [1, 2, 6] and fake.batches == [1, 2]
    assert len(hands) == 1
    np.testing.assert_allclose(hands[0].keypoints, pts, atol=2.0)  # a crop pixel: ~2 px


def _found(keypoints, presence=0.99):
    from handtex.frontend.roi import bbox_to_rect

    kp = np.asarray(keypoints, float)
    return Hand(
        keypoints=kp,
        landmarks=np.c_[kp, np.zeros(21)],
        world_landmarks=np.zeros((21, 3)),
        presence=presence,
        right_score=0.9,
        side="right",
        rect=bbox_to_rect(np.r_[kp.min(0), kp.max(0)]),
    )


def test_same_hand_drops_repeats_and_partial_readings_but_keeps_interlaced_hands():
    s = FrontEndSettings()
    args = (s.duplicate_cover, s.duplicate_distance, s.partial_area)
    hand = _found(HAND)
    # Read again a few pixels off: the same hand.
    assert same_hand(_found(HAND + 2.0, 0.9), hand, *args)
    # Two fingers read as a small hand inside it (box 1/10 of the hand's): the same hand.
    fingers = HAND[[5, 9]].mean(0) + (HAND - HAND.mean(0)) * 0.3
    assert same_hand(_found(fingers, 0.7), hand, *args)
    # The other hand of an interlaced pair: the same box, its wrist where this one's fingers
    # are (the hand turned half round about its centre) -- two hands.
    other = rotate(HAND, math.pi, pivot=HAND.mean(0))
    assert not same_hand(_found(other, 0.95), hand, *args)
    assert same_hand(_found(other, 0.95), hand, s.duplicate_cover, None)  # boxes alone: one
    # Side by side, a third overlapping: two hands.
    assert not same_hand(_found(HAND + [60.0, 0.0], 0.9), hand, *args)
