"""The real-photo front end: palm detector -> hand rects -> landmark network, two passes.

`HandFrontEnd` glues the numpy rules of this package around two network callables (the
service and the benchmark wrap onnxruntime sessions; tests pass fakes):

- `palm_model(images)`: uint8 (B, 192, 192, 3) RGB -> (box_regressors (B, 2016, 18),
  score_logits (B, 2016) or (B, 2016, 1));
- `landmark_model(images)`: uint8 (B, 224, 224, 3) RGB -> dict with `landmarks`
  (B, 21, 3) crop pixels, `presence` (B,), `handedness` (B,), `world_landmarks` (B, 21, 3).

Two paths, each network call batched:
- `detect_hands(image)`: MediaPipe's chain (letterboxed photo -> palms -> hand rects ->
  landmarks), then a second landmark pass on the upright rect from the first pass's
  landmarks, cropped plain and mirrored, the more present kept. One detector call (B = 1),
  then two landmark calls: 1 + 2 crops per candidate palm (at most `max_hands`).
  Small hands: after the whole photo, overlapping tile grids (2 x 2, then 3 x 3) each get
  one more detector call, only while fewer hands than wanted are found and only where the
  tiles show the detector more pixels than the whole photo did (`detector_passes`); a tile
  palm that is a palm already seen (`handtex.frontend.nms.same_palm`) gets no crops.
- `landmarks_in_box(image, bbox)`: the caller's axis-aligned hand box. First pass: the box
  at 0, 90, 180 and 270 degrees in one call; second pass: the most present first pass
  re-cropped upright from its own keypoints, plain and mirrored, in one more call; the
  more present wins. 6 crops.

Why these defaults: four rotations keep the score at every quarter turn of the photo, and
the mirrored trial is test-time augmentation (the network is not equally sure of both
chiralities); a low detector threshold finds every hand because each candidate must also
pass the landmark network's presence (DETECTION_CANDIDATE_SCORE). The tiles find hands too
small for the detector's 192 px view of the whole photo (a 40 px hand in a 1280 px photo is
6 px there, 12 px in a 3 x 3 tile); their hands need a higher presence
(`tile_presence_threshold`). Figures:
bench/results/measured_defaults.md, today's in bench/results/real.md, the tiles' recall, false
hands and cost in bench/results/recall.md.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from PIL import Image

from handtex.camera import apply_affine, invert_affine, warp_crop
from handtex.frontend.anchors import ssd_anchors
from handtex.frontend.landmarks import (
    LANDMARK_INPUT_SIZE,
    PRESENCE_THRESHOLD,
    landmarks_to_image,
    right_hand_score,
    world_landmarks_to_image,
)
from handtex.frontend.nms import (
    NMS_IOU_THRESHOLD,
    SAME_PALM_DISTANCE,
    same_palm,
    weighted_nms,
)
from handtex.frontend.palm import (
    PALM_INPUT_SIZE,
    PalmDetections,
    decode_palm_detections,
    letterbox_matrix,
)
from handtex.frontend.pose import (
    BodyPass,
    PoseModels,
    covered,
    visible_hands,
)
from handtex.frontend.roi import (
    RotatedRect,
    bbox_to_rect,
    landmarks_to_hand_rect,
    palm_to_hand_rect,
    rect_to_crop_matrix,
)

log = logging.getLogger(__name__)

# Lower than MediaPipe's MIN_SCORE (0.5): see the module docstring.
DETECTION_CANDIDATE_SCORE = 0.2
MIN_RECT_SIDE = 4.0  # pixels; a landmark rect smaller than this is not a hand
TILING_CHOICES = ("never", "auto", "always")
POSE_CHOICES = ("never", "auto", "always")
# An n x n grid's tiles are TILE_SIDE / n of the photo's longer side: neighbours then overlap
# by half a tile or more (n <= 3), so a hand smaller than the overlap lies whole in one tile.
TILE_SIDE = 1.5

# (H, W, 3) uint8 RGB array, or the same photo as an RGB PIL image.
ImageLike = np.ndarray | Image.Image
PalmModel = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
LandmarkModel = Callable[[np.ndarray], dict[str, np.ndarray]]


@dataclass(frozen=True)
class FrontEndSettings:
    """Knobs of the two paths; defaults chosen on real photos (the module docstring).

    box_scale: crop side / longer side of a given box (first pass).
    box_rotations_deg: first-pass crop rotations for a given box (clockwise on screen).
    mirror_first_pass: also run the first pass on the mirrored crops of a given box.
    box_second_passes: how many of the best first passes (by presence) get an upright
        second pass; 0 keeps the best first pass as it is.
    mirror_second_pass: each second pass crops its upright rect both plain and mirrored
        (else with the mirroring of the first pass it comes from).
    rect_first_pass: a palm's (or the body's) hand rect first gets one landmark crop whose
        keypoints place the upright second pass; False crops the rect itself the way the
        second pass would (plain and mirrored), one crop and one call fewer per hand,
        MediaPipe's single pass with the mirrored trial. Why on: on the dev photos the
        mesh's PCK@0.10 of the one hand /reconstruct keeps is 0.864 with it and 0.835
        without (bench/results/real.md, issue 25), for about one crop's time.
    detector_mirror: the detector also sees the mirrored photo (in the whole-photo pass).
    detector_tiles: tile grids tried after the whole photo, for small hands, in order: n
        gives square tiles of side 1.5 / n of the photo's longer side spread over the photo
        (`tile_views`), one detector call per grid.
    tiling: "auto" runs a grid only while fewer hands than wanted are found and only if its
        tiles are at least `min_tile_side` photo pixels (else they only upsample what the
        whole photo showed); "always" runs every grid; "never" none (MediaPipe's chain).
    min_tile_side: photo pixels a tile needs for "auto" (the detector's input side: a tile
        smaller than that adds no pixels).
    min_detection_score: palm candidates kept before NMS. MediaPipe's 0.5 misses hands
        that its landmark network then finds; candidates are verified by presence anyway.
    nms_iou: the palm detector's NMS threshold (palm_detection_cpu.pbtxt).
    same_palm_distance: palms merge only if their wrist and middle MCP also agree within
        this share of the palm box (`handtex.frontend.nms`), so touching hands stay two;
        None: IoU alone, MediaPipe's rule.
    presence_threshold: a detected hand is kept above it (hand_landmark_cpu.pbtxt).
    tile_presence_threshold: the same for a hand first found by a tile pass: its palm is one
        of many more candidates (several views, each magnified), so it needs more evidence;
        0.9 rather than 0.5 dropped the tiles' hands on hand-free photos
        (bench/results/recall.md).
    max_hands: hands returned at most, and the palms of one detector pass that get
        landmark crops, best first (MediaPipe's num_hands; 8 rather than 4 for group photos).
    duplicate_cover: a less present hand with more than this share of its keypoint box
        inside a kept hand's box is that hand again (`same_hand`)...
    duplicate_distance: ...if their keypoints also lie within this share of the box's
        longer side of each other on average (None: the boxes alone). Interlaced hands
        share a box but not their keypoints; two detections of one hand converge on both...
    partial_area: ...or if its box is smaller than this share of the kept one's: the landmark
        network read a part of the hand (two fingers, a fist's knuckles) as a small hand.
    pose: hand regions from the body (`handtex.frontend.pose`, MediaPipe Holistic's chain),
        for a front end given the pose networks: "auto" runs the pose pass after the
        detector passes only while fewer hands than wanted are found, "always" on every
        photo, "never" not at all; either way only the visible pose hands that no found
        hand covers get landmark crops. Never with a given box.
    pose_max_people: people the pose landmark network reads at most (best detections).
    pose_hand_visibility: a pose hand is tried when its wrist's visibility is above this
        (MediaPipe Holistic: 0.1; higher, fewer crops on hands the pose only guesses).
    pose_presence_threshold: a hand from the pose is kept above this landmark presence.
    """

    box_scale: float = 1.4
    box_rotations_deg: tuple[float, ...] = (0.0, 90.0, 180.0, 270.0)
    mirror_first_pass: bool = False
    box_second_passes: int = 1
    mirror_second_pass: bool = True
    rect_first_pass: bool = True
    detector_mirror: bool = False
    detector_tiles: tuple[int, ...] = (2, 3)
    tiling: str = "auto"
    min_tile_side: float = float(PALM_INPUT_SIZE)
    min_detection_score: float = DETECTION_CANDIDATE_SCORE
    nms_iou: float = NMS_IOU_THRESHOLD
    same_palm_distance: float | None = SAME_PALM_DISTANCE
    presence_threshold: float = PRESENCE_THRESHOLD
    tile_presence_threshold: float = 0.9
    max_hands: int = 8
    duplicate_cover: float = 0.5
    duplicate_distance: float | None = 0.25
    partial_area: float = 0.6
    pose: str = "never"
    pose_max_people: int = 2
    pose_hand_visibility: float = 0.5
    pose_presence_threshold: float = PRESENCE_THRESHOLD

    def __post_init__(self) -> None:
        if self.tiling not in TILING_CHOICES:
            raise ValueError(f"tiling must be one of {TILING_CHOICES}, not {self.tiling!r}")
        if self.pose not in POSE_CHOICES:
            raise ValueError(f"pose must be one of {POSE_CHOICES}, not {self.pose!r}")
        if self.pose_max_people < 1:
            raise ValueError(f"pose_max_people must be at least 1, not {self.pose_max_people}")
        if any(int(n) != n or n < 2 for n in self.detector_tiles):
            raise ValueError(f"detector_tiles are grid sizes >= 2, not {self.detector_tiles}")
        if self.max_hands < 1:
            raise ValueError(f"max_hands must be at least 1, not {self.max_hands}")

    def box_first_pass_crops(self) -> int:
        return len(self.box_rotations_deg) * (2 if self.mirror_first_pass else 1)

    def box_second_pass_crops(self) -> int:
        n = min(self.box_second_passes, self.box_first_pass_crops())
        return n * (2 if self.mirror_second_pass else 1)

    def box_crops(self) -> int:
        """Landmark crops `landmarks_in_box` runs in all."""
        return self.box_first_pass_crops() + self.box_second_pass_crops()


@dataclass
class Hand:
    """One hand in a photo, image pixels unless said.

    keypoints: (21, 2) the landmark network's keypoints, MediaPipe/OpenPose order.
    landmarks: (21, 3) the same with MediaPipe's relative depth z (image-pixel scale / 0.4).
    world_landmarks: (21, 3) metric, hand-centred, in the image's axes (x right, y down).
    presence: probability that the final crop holds a hand.
    right_score: probability of a right hand (handedness, for the unmirrored photo).
    side: "right" or "left" -- the caller's when given, else from `right_score`.
    rect: the final landmark crop's rotated rect; mirrored: whether that crop was mirrored.
    detection_box, detection_score: the palm detection behind the hand (None for a given box).
    detector_pass: the detector pass that found it ("photo", "tiles 2x2", ...; None for a
        given box or a tracked hand).
    crop_landmarks (C, 21, 3), crop_world (C, 21, 3), crop_presence (C,): every landmark crop
    read for this hand (both passes, the kept one included), for callers that combine them
    (the fit fuses their world landmarks, `handtex.fit_correction`).
    """

    keypoints: np.ndarray
    landmarks: np.ndarray
    world_landmarks: np.ndarray
    presence: float
    right_score: float
    side: str
    rect: RotatedRect
    mirrored: bool = False
    detection_box: np.ndarray | None = None
    detection_score: float | None = None
    detector_pass: str | None = None
    crops: int = field(default=0, repr=False)  # landmark crops spent on this hand
    crop_landmarks: np.ndarray | None = field(default=None, repr=False)
    crop_world: np.ndarray | None = field(default=None, repr=False)
    crop_presence: np.ndarray | None = field(default=None, repr=False)

    @property
    def handedness_score(self) -> float:
        """Confidence of `side` as the network sees it (1 - right_score for "left")."""
        return self.side_score(self.side)

    def side_score(self, side: str) -> float:
        """The network's probability that this is a `side` ("right" or "left") hand."""
        return self.right_score if side == "right" else 1.0 - self.right_score

    @property
    def bbox(self) -> np.ndarray:
        """(4,) [x1, y1, x2, y2] tight around the 21 keypoints."""
        return np.concatenate([self.keypoints.min(0), self.keypoints.max(0)])


@dataclass(frozen=True)
class DetectorPass:
    """One detector call: its views, batched, and what to call it.

    name: "photo" (the letterboxed photo, and its mirror) or "tiles NxN".
    views: (V, 2, 3) image -> detector input affines (input pixels).
    mirrored: views[1] is views[0] mirrored (its input is a flip, not a second warp).
    """

    name: str
    views: np.ndarray
    mirrored: bool = False


@dataclass
class _Crop:
    rect: RotatedRect
    mirrored: bool
    landmarks: np.ndarray  # (21, 3) image pixels
    world: np.ndarray  # (21, 3)
    presence: float
    right_score: float


class HandFrontEnd:
    """MediaPipe's hand front end over two network callables (see the module docstring)."""

    def __init__(
        self,
        palm_model: PalmModel | None,
        landmark_model: LandmarkModel,
        settings: FrontEndSettings | None = None,
        pose_models: PoseModels | None = None,
    ) -> None:
        self.palm_model = palm_model
        self.landmark_model = landmark_model
        self.settings = settings or FrontEndSettings()
        self.anchors = ssd_anchors()
        # Hand regions from the body (settings.pose), when the pose networks are given.
        self.body = BodyPass(pose_models) if pose_models is not None else None

    # -- detector -------------------------------------------------------------------------
    def detector_passes(self, width: int, height: int) -> list[DetectorPass]:
        """The detector passes a `width` x `height` photo can get, in order: the whole photo,
        then each grid of `detector_tiles` that `tiling` allows for this size ("auto": tiles
        of at least `min_tile_side` pixels; whether a grid runs also depends on the hands
        found before it, `detect_hands`)."""
        s = self.settings
        passes = [
            DetectorPass(
                "photo",
                np.stack(detector_views(width, height, s.detector_mirror)),
                s.detector_mirror,
            )
        ]
        if s.tiling == "never":
            return passes
        for n in s.detector_tiles:
            side = tile_side(width, height, n)
            if s.tiling == "auto" and side < s.min_tile_side:
                continue
            passes.append(DetectorPass(f"tiles {n}x{n}", np.stack(tile_views(width, height, n))))
        return passes

    def detect_palms(
        self, image: ImageLike, detector_pass: DetectorPass | None = None
    ) -> PalmDetections:
        """Palm detections in image pixels, best first, after weighted NMS: one detector call.

        Args:
            image: (H, W, 3) uint8 RGB (or an RGB PIL image).
            detector_pass: which views (default: the whole photo, `detector_passes(...)[0]`).
        """
        if self.palm_model is None:
            raise ValueError("this front end has no palm model")
        s = self.settings
        photo = _as_array(image)
        if detector_pass is None:
            detector_pass = self.detector_passes(photo.shape[1], photo.shape[0])[0]
        views = detector_pass.views
        batch = np.empty(
            (len(views), PALM_INPUT_SIZE, PALM_INPUT_SIZE, *photo.shape[2:]), photo.dtype
        )
        warp_crop(photo, views[0], PALM_INPUT_SIZE, out=batch[0])
        if detector_pass.mirrored:  # views[1]: views[0] mirrored, i.e. flipped (tested)
            _flip_into(batch[0], batch[1])
        for i in range(2 if detector_pass.mirrored else 1, len(views)):
            warp_crop(photo, views[i], PALM_INPUT_SIZE, out=batch[i])
        box_regressors, score_logits = self.palm_model(batch)
        parts = []
        for i, view in enumerate(views):
            det = decode_palm_detections(
                np.asarray(box_regressors)[i],
                np.asarray(score_logits)[i],
                self.anchors,
                min_score=s.min_detection_score,
            )
            # Normalised input -> input pixels -> image pixels.
            to_image = invert_affine(view)
            to_image[:, :2] *= PALM_INPUT_SIZE
            parts.append(det.transformed(to_image))
        # IoU does not change under the views' scale and shift, so NMS in image pixels is
        # MediaPipe's NMS in its normalised frame; a tile's palm and the same palm in another
        # tile merge here.
        return weighted_nms(
            PalmDetections.concatenate(parts), s.nms_iou, same_palm_distance=s.same_palm_distance
        )

    def detect_hands(
        self, image: ImageLike, side: str | None = None, wanted: int | None = None
    ) -> list[Hand]:
        """Every hand the detector finds (at most `max_hands`), by decreasing presence.

        Args:
            image: (H, W, 3) uint8 RGB (or an RGB PIL image).
            side: "right"/"left" to impose a side on every hand, None to take the network's.
            wanted: with tiling "auto", the tile passes stop once this many hands are found
                (default `max_hands`; 1 for a caller that keeps only the best hand); fewer
                than `max_hands` also ranks each pass's palms by their first landmark pass
                and gives the second pass to the best first (`hands_from_palms`).
        """
        _check_side(side)
        image = _as_array(image)
        s = self.settings
        few = wanted is not None and wanted < s.max_hands  # e.g. the best hand alone
        wanted = s.max_hands if wanted is None else max(1, min(wanted, s.max_hands))
        hands: list[Hand] = []
        seen: PalmDetections | None = None
        for i, detector_pass in enumerate(self.detector_passes(image.shape[1], image.shape[0])):
            if i > 0 and s.tiling == "auto" and len(hands) >= wanted:
                break
            palms = self.detect_palms(image, detector_pass)
            if seen is not None and len(seen) and len(palms):
                # A palm an earlier pass already cropped would only find that hand again.
                new = [
                    not same_palm(palms.take([j]), seen, s.nms_iou, s.same_palm_distance).any()
                    for j in range(len(palms))
                ]
                palms = palms.take(np.flatnonzero(new))
            # Only the palms cropped now count as seen: one past the cap may get a tile's turn.
            palms = palms.take(np.arange(min(len(palms), s.max_hands)))
            seen = palms if seen is None else PalmDetections.concatenate([seen, palms])
            threshold = s.presence_threshold if i == 0 else s.tile_presence_threshold
            found = self.hands_from_palms(
                image,
                palms,
                side,
                detector_pass.name,
                threshold,
                wanted - len(hands) if few else None,
            )
            if found:
                log.debug(
                    "%s: %d hand(s) from %d palm(s)", detector_pass.name, len(found), len(palms)
                )
            hands = self._drop_duplicates(hands + found)
        if self.pose_pass_runs(len(hands), wanted):
            hands = self._drop_duplicates(hands + self.hands_from_body(image, hands, side))
        return hands[: s.max_hands]

    def pose_pass_runs(self, found: int, wanted: int) -> bool:
        """Whether `detect_hands` runs the pose pass after its detector passes found `found`
        hands of `wanted` (settings.pose; never without the pose networks)."""
        mode = self.settings.pose
        if self.body is None or mode == "never":
            return False
        return mode == "always" or found < wanted

    def hands_from_body(
        self, image: ImageLike, found: Sequence[Hand] = (), side: str | None = None
    ) -> list[Hand]:
        """Hands from the pose (`handtex.frontend.pose`): the people's visible hands that no
        `found` hand covers, each re-cropped and read by the landmark network's two passes
        (`hands_from_rects`); those present above `pose_presence_threshold`, marked "pose".
        Calls: pose detector, pose landmarks (if a person), re-crop and two landmark calls
        (if a hand is left to look for)."""
        if self.body is None:
            return []
        s = self.settings
        image = _as_array(image)
        people = self.body.people(image, s.pose_max_people)
        boxes = [h.bbox for h in found]
        todo = [h for h in visible_hands(people, s.pose_hand_visibility) if not covered(h, boxes)]
        log.debug("pose: %d people, %d hand(s) to look for", len(people), len(todo))
        # A re-crop that points nowhere (its two points on one spot) gives no hand rect.
        rects = [
            r
            for r in self.body.hand_rects(image, todo)
            if all(map(math.isfinite, (r.cx, r.cy, r.width, r.rotation)))
            and r.width >= MIN_RECT_SIDE
        ]
        return self.hands_from_rects(image, rects, side, "pose", s.pose_presence_threshold)

    def hands_from_palms(
        self,
        image: ImageLike,
        palms: PalmDetections,
        side: str | None = None,
        detector_pass: str = "photo",
        presence_threshold: float | None = None,
        wanted: int | None = None,
    ) -> list[Hand]:
        """The two landmark passes (`hands_from_rects`) on each palm's hand rect, each hand
        carrying its palm's box and score.

        Args:
            image: (H, W, 3) uint8 RGB; palms: detections in its pixels (`detect_palms`).
        """
        if not len(palms):
            return []
        rects = [palm_to_hand_rect(b, k) for b, k in zip(palms.boxes, palms.keypoints, strict=True)]
        return self.hands_from_rects(
            image, rects, side, detector_pass, presence_threshold, wanted, palms
        )

    def hands_from_rects(
        self,
        image: ImageLike,
        rects: Sequence[RotatedRect],
        side: str | None = None,
        detector_pass: str = "photo",
        presence_threshold: float | None = None,
        wanted: int | None = None,
        palms: PalmDetections | None = None,
    ) -> list[Hand]:
        """The two landmark passes (1 + 2 crops; 2 without `rect_first_pass`) on hand
        rects (a palm's, or one from the body, `handtex.frontend.pose`); the hands present
        above `presence_threshold` (default the settings'), in the rects' order, each marked
        as `detector_pass`'s and with the box and score of `palms` (one per rect) when given.

        First pass: every rect, one landmark call. Second pass: with `wanted` (fewer hands
        wanted than there are rects, e.g. 1 for a caller that keeps the best hand), first
        the `wanted` rects whose first pass is most present, in one call, and the others in
        one more call only if those did not give enough hands; else every rect in one call.
        Why: a photo's extra palm candidates (a second hand, a face, a knee) cost two crops
        each in the second pass, and the first pass's presence already ranks them.
        """
        image = _as_array(image)
        threshold = self.settings.presence_threshold
        if presence_threshold is not None:
            threshold = presence_threshold
        if not len(rects):
            return []
        first = None  # without the first pass, the rects themselves are cropped as upright
        if self.settings.rect_first_pass:
            first = self._landmarks(image, list(rects), [False] * len(rects))
        flips = (False, True) if self.settings.mirror_second_pass else (False,)
        per_hand = len(flips)
        if wanted is None or wanted >= len(rects) or first is None:
            rounds = [list(range(len(rects)))]
        else:
            order = sorted(range(len(first)), key=lambda i: -first[i].presence)
            rounds = [order[:wanted], order[wanted:]]
        found: dict[int, Hand] = {}
        for ids in rounds:
            if wanted is not None and len(found) >= wanted:
                break
            upright = [rects[i] if first is None else _next_rect(first[i]) for i in ids]
            second = self._landmarks(
                image, [r for r in upright for _ in flips], [f for _ in ids for f in flips]
            )
            for n, i in enumerate(ids):
                own = second[n * per_hand : (n + 1) * per_hand]
                best = max(own, key=lambda c: c.presence)
                if best.presence > threshold:
                    box = None if palms is None else palms.boxes[i]
                    score = None if palms is None else palms.scores[i]
                    readings = own if first is None else [first[i], *own]
                    hand = self._hand(best, side, len(readings), box, score, readings)
                    hand.detector_pass = detector_pass
                    found[i] = hand
        return [found[i] for i in sorted(found)]

    # -- given box ------------------------------------------------------------------------
    def landmarks_in_box(self, image: ImageLike, bbox, side: str | None = None) -> Hand:
        """The hand in an axis-aligned box [x1, y1, x2, y2] (image pixels).

        First pass: one crop per rotation in `box_rotations_deg` (x2 with
        `mirror_first_pass`), one landmark call; second pass: the `box_second_passes` best
        first passes re-cropped upright from their own keypoints (plain and mirrored with
        `mirror_second_pass`), one more call. The second-pass crop with the highest presence
        wins. The hand is returned even when its presence is low: the caller said it is there.
        """
        _check_side(side)
        image = _as_array(image)
        s = self.settings
        flips = [False, True] if s.mirror_first_pass else [False]
        rects, mirrored = [], []
        for flip in flips:
            for deg in s.box_rotations_deg:
                rects.append(bbox_to_rect(bbox, s.box_scale, math.radians(deg)))
                mirrored.append(flip)
        first = self._landmarks(image, rects, mirrored)
        crops = s.box_crops()
        n_second = min(s.box_second_passes, len(first))
        if n_second == 0:
            return self._hand(max(first, key=lambda c: c.presence), side, crops, readings=first)
        order = np.argsort([-c.presence for c in first], kind="stable")[:n_second]
        upright = [_next_rect(first[i]) for i in order]
        rects, mirrored = [], []
        for i, rect in zip(order, upright, strict=True):
            for flip in (False, True) if s.mirror_second_pass else (first[i].mirrored,):
                rects.append(rect)
                mirrored.append(flip)
        second = self._landmarks(image, rects, mirrored)
        best = max(second, key=lambda c: c.presence)
        return self._hand(best, side, crops, readings=[*first, *second])

    # -- video ----------------------------------------------------------------------------
    def track_hands(
        self, image: ImageLike, previous: Sequence[Hand], side: str | None = None
    ) -> list[Hand]:
        """MediaPipe's tracking step: each hand of the previous video frame read again in the
        upright rect of its own keypoints (`landmarks_to_hand_rect`), with that hand's
        mirroring; one crop per hand, all in one landmark call, no detector.

        Returns one `Hand` per previous hand, in order, whatever its presence: the caller
        decides when a track is lost (below `settings.presence_threshold`, MediaPipe's rule).
        """
        _check_side(side)
        if not previous:
            return []
        image = _as_array(image)
        rects = [_upright_rect(h.keypoints, h.rect) for h in previous]
        crops = self._landmarks(image, rects, [h.mirrored for h in previous])
        return [
            self._hand(c, side, 1, h.detection_box, h.detection_score)
            for c, h in zip(crops, previous, strict=True)
        ]

    # -- shared ---------------------------------------------------------------------------
    def _landmarks(
        self, image: np.ndarray, rects: Sequence[RotatedRect], mirrored: Sequence[bool]
    ) -> list[_Crop]:
        """One batched landmark call over the crops of `rects` -> outputs in image pixels."""
        size = LANDMARK_INPUT_SIZE
        matrices = np.stack(
            [rect_to_crop_matrix(r, size, f) for r, f in zip(rects, mirrored, strict=True)]
        )
        batch = np.empty((len(rects), size, size, *image.shape[2:]), image.dtype)
        for i, (m, crop) in enumerate(zip(matrices, batch, strict=True)):
            # A rect's mirrored crop is its plain crop flipped (the second pass asks for both;
            # tested equal to warping the mirrored matrix): no second warp.
            twin = next(
                (j for j in range(i) if rects[j] == rects[i] and mirrored[j] != mirrored[i]), None
            )
            if twin is None:
                warp_crop(image, m, size, out=crop)
            else:
                _flip_into(batch[twin], crop)
        out = self.landmark_model(batch)
        # Every crop's outputs to the image at once (one batched inverse, not one per crop).
        lm = landmarks_to_image(
            np.asarray(out["landmarks"], dtype=np.float64).reshape(len(rects), -1, 3), matrices
        )
        world = world_landmarks_to_image(
            np.asarray(out["world_landmarks"], dtype=np.float64).reshape(len(rects), -1, 3),
            matrices,
        )
        presence = np.asarray(out["presence"], dtype=np.float64).reshape(-1)
        right = right_hand_score(np.asarray(out["handedness"]).reshape(-1), list(mirrored))
        return [
            _Crop(
                rects[i],
                bool(mirrored[i]),
                lm[i],
                world[i],
                float(presence[i]),
                float(right[i]),
            )
            for i in range(len(rects))
        ]

    @staticmethod
    def _hand(
        crop: _Crop,
        side: str | None,
        crops: int,
        box=None,
        score: float | None = None,
        readings: Sequence[_Crop] = (),
    ) -> Hand:
        readings = list(readings) or [crop]
        return Hand(
            keypoints=crop.landmarks[:, :2].copy(),
            landmarks=crop.landmarks,
            world_landmarks=crop.world,
            presence=crop.presence,
            right_score=crop.right_score,
            side=side or ("right" if crop.right_score >= 0.5 else "left"),
            rect=crop.rect,
            mirrored=crop.mirrored,
            detection_box=None if box is None else np.asarray(box, dtype=np.float64),
            detection_score=None if score is None else float(score),
            crops=crops,
            crop_landmarks=np.stack([c.landmarks for c in readings]),
            crop_world=np.stack([c.world for c in readings]),
            crop_presence=np.array([c.presence for c in readings]),
        )

    def _drop_duplicates(self, hands: list[Hand]) -> list[Hand]:
        """Most present first; a hand that is a kept one again (`same_hand`) is dropped.

        Two palm detections of one hand (e.g. palm and back, or two fists, or a photo's and a
        tile's) converge on the same keypoints after the landmark passes.
        """
        s = self.settings
        kept: list[Hand] = []
        for hand in sorted(hands, key=lambda h: -h.presence):
            if any(
                same_hand(hand, k, s.duplicate_cover, s.duplicate_distance, s.partial_area)
                for k in kept
            ):
                log.debug("dropped a duplicate hand at %s", hand.bbox.round(1).tolist())
                continue
            kept.append(hand)
        return kept


def _flip_into(image: np.ndarray, out: np.ndarray) -> None:
    """`out[...] = image[:, ::-1]` for (H, W, C) uint8 crops, by OpenCV (30x numpy's copy
    through a negative stride); `out` is a contiguous item of a batch."""
    import cv2

    flipped = cv2.flip(image, 1, dst=out)
    if not np.shares_memory(flipped, out):  # OpenCV could not write into it
        out[...] = flipped


def same_hand(
    hand: Hand, kept: Hand, cover: float, distance: float | None, partial_area: float = 0.0
) -> bool:
    """Whether `hand` is `kept` found again: more than `cover` of its keypoint box inside
    kept's, and either its box is smaller than `partial_area` x kept's (a part of the hand
    read as a small hand) or, unless `distance` is None, their keypoints (21, 2) lie within
    `distance` x the larger box's longer side of each other on average."""
    box, other = hand.bbox, kept.bbox
    inter = np.prod(
        np.clip(np.minimum(box[2:], other[2:]) - np.maximum(box[:2], other[:2]), 0, None)
    )
    area, kept_area = (float(np.prod(b[2:] - b[:2])) for b in (box, other))
    if area <= 0.0 or inter <= cover * area:
        return False
    if distance is None or area < partial_area * kept_area:
        return True
    side = max(float(np.max(b[2:] - b[:2])) for b in (box, other))
    return float(np.linalg.norm(hand.keypoints - kept.keypoints, axis=-1).mean()) <= distance * side


def detector_views(width: int, height: int, mirror: bool = False) -> list[np.ndarray]:
    """Image -> detector input affines (2, 3) of the whole-photo pass: the letterboxed photo
    and, with `mirror`, its mirror."""
    size = PALM_INPUT_SIZE
    full = letterbox_matrix(width, height, size)
    views = [full]
    if mirror:
        views.append(np.array([[-1.0, 0.0, size], [0.0, 1.0, 0.0]]) @ np.vstack([full, [0, 0, 1]]))
    return views


def tile_side(width: int, height: int, tiles: int) -> float:
    """The side in photo pixels of a tile of the `tiles` x `tiles` grid (`tile_views`)."""
    return min(TILE_SIDE / tiles, 1.0) * float(max(width, height))


def tile_views(width: int, height: int, tiles: int) -> list[np.ndarray]:
    """Image -> detector input affines (2, 3) of an n x n grid of square tiles, row-major.

    Each tile has side `tile_side` (1.5 / n of the photo's longer side), so neighbours along
    the longer side overlap by half a tile for n = 3 (two thirds for n = 2). Along the
    shorter side the tiles keep that stride and only as many rows (or columns) are used as
    cover it, spread evenly; a side shorter than a tile gets one, centred (black outside).
    """
    size = PALM_INPUT_SIZE
    side = tile_side(width, height, tiles)
    stride = (max(width, height) - side) / (tiles - 1)
    corners_per_axis = []
    for extent in (width, height):
        if extent <= side:
            corners_per_axis.append(np.array([(extent - side) / 2.0]))
            continue
        count = int(math.ceil((extent - side) / stride - 1e-9)) + 1
        corners_per_axis.append(np.linspace(0.0, extent - side, count))
    k = size / side
    return [
        np.array([[k, 0.0, -k * x], [0.0, k, -k * y]])
        for y in corners_per_axis[1]
        for x in corners_per_axis[0]
    ]


def _as_array(image: ImageLike) -> np.ndarray:
    """The photo as a C-contiguous (H, W, 3) uint8 array (crops read it in place)."""
    return np.ascontiguousarray(np.asarray(image))


def _check_side(side: str | None) -> None:
    if side not in (None, "right", "left"):
        raise ValueError(f"side must be 'right', 'left' or None, not {side!r}")


def _next_rect(crop: _Crop) -> RotatedRect:
    """The upright rect from a crop's landmarks, or the crop's own rect when degenerate."""
    return _upright_rect(crop.landmarks[:, :2], crop.rect)


def _upright_rect(keypoints: np.ndarray, fallback: RotatedRect) -> RotatedRect:
    """The upright hand rect of keypoints (21, 2), or `fallback` when it is degenerate.

    A crop without a hand can put its landmarks on one spot (a zero-size rect).
    """
    rect = landmarks_to_hand_rect(keypoints)
    values = (rect.cx, rect.cy, rect.width, rect.height, rect.rotation)
    if not all(map(math.isfinite, values)) or min(rect.width, rect.height) < MIN_RECT_SIDE:
        return fallback
    return rect


def keypoints_in_crop(hand: Hand, size: int = LANDMARK_INPUT_SIZE) -> np.ndarray:
    """A hand's keypoints (21, 2) in the pixels of its final crop (for drawing, debugging)."""
    return apply_affine(rect_to_crop_matrix(hand.rect, size, hand.mirrored), hand.keypoints)
