"""Hands tracked over video frames, MediaPipe's way: the detector only when it is needed.

Each frame, every live track is read again by the landmark network in the upright rect of
its previous keypoints (`HandFrontEnd.track_hands`: one crop per hand, no detector). A track
whose presence falls below the front end's threshold is lost. The palm detector runs when
fewer than `max_hands` hands are tracked and either nothing is tracked, a track was lost this
frame, or `detect_every` frames have passed since it last ran (a new hand entering the view
is found within that many frames). A detection overlapping a live track is that track's
hand; another one resumes a track lost in the last `patience` frames near the same place (so
a hand that is briefly hidden keeps its identity and its texture), else starts a new track.

Identities: integer ids from 0, never reused within a video. A track's side is the running
mean of the landmark network's handedness over its frames (one frame's handedness flickers
on an edge-on hand; the mean does not), unless the caller imposes one. The keypoints the
pipeline gets are smoothed (`smoothing.HandSmoother`) while the next frame's crop comes from
the raw keypoints, so the crop never lags a moving hand.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from handtex.fit import HandParams
from handtex.frontend.nms import box_iou
from handtex.frontend.pipeline import Hand, HandFrontEnd
from service.batch.smoothing import HandSmoother
from service.batch.texture_memory import TextureMemory

log = logging.getLogger(__name__)

SAME_HAND_IOU = 0.3  # a detection over a live track's keypoint box is that track's hand
DUPLICATE_TRACK_IOU = 0.5  # two live tracks overlapping more have converged on one hand
RESUME_IOU = 0.1  # a detection near a recently lost track's last box resumes it
WARM_START_RESIDUAL = 0.05  # the last fit starts the next one if its error / box was below


@dataclass
class Track:
    """One hand followed over frames.

    hand: the front end's last reading (raw keypoints: the next crop comes from them).
    smoothed: the same hand with smoothed keypoints and the track's side (what is fitted).
    right_score_mean: running mean of the handedness. first, last: frame indices seen.
    params: the last fit's parameters in the photo's frame (the next fit's start), or None.
    """

    id: int
    hand: Hand
    smoothed: Hand
    first: int
    last: int
    memory: TextureMemory | None = None
    smoother: HandSmoother | None = None
    right_score_mean: float = 0.5
    frames: int = 0
    active: bool = True
    params: HandParams | None = field(default=None, repr=False)
    params_side: str | None = None

    @property
    def box_side(self) -> float:
        x1, y1, x2, y2 = self.hand.bbox
        return float(max(x2 - x1, y2 - y1, 1.0))


@dataclass
class TrackerStats:
    """How often each network ran: detector calls, landmark crops for tracking."""

    frames: int = 0
    detector_calls: int = 0
    tracking_crops: int = 0
    lost: int = 0
    started: int = 0
    resumed: int = 0


class HandTracker:
    """Tracks up to `max_hands` hands over the frames of one video (module docstring)."""

    def __init__(
        self,
        frontend: HandFrontEnd,
        max_hands: int = 2,
        detect_every: int = 30,
        side: str | None = None,
        patience: int = 15,
        memory: Callable[[], TextureMemory] | None = None,
        smoother: Callable[[], HandSmoother] | None = None,
        track: bool = True,
    ):
        """track=False runs the detector chain on every frame (the single-photo path) and
        only matches its hands to the tracks by their boxes: the baseline tracking beats."""
        if max_hands < 1:
            raise ValueError(f"max_hands must be at least 1, got {max_hands}")
        self.frontend, self.max_hands, self.detect_every = frontend, max_hands, detect_every
        self.track = track
        self.side, self.patience = side, patience
        self._memory, self._smoother = memory, smoother
        self.tracks: list[Track] = []
        self.stats = TrackerStats()
        self._last_detection = -(10**9)
        self._next_id = 0

    def live(self) -> list[Track]:
        return [t for t in self.tracks if t.active]

    def step(self, image: np.ndarray, frame: int, t: float) -> list[Track]:
        """Track the hands into frame `frame` (index) at time `t` s; the live tracks by id."""
        self.stats.frames += 1
        if not self.track:
            for tr in self.live():  # every hand found again, resumed by its box if near
                tr.active = False
            self._detect(image, frame, t)
            return sorted(self.live(), key=lambda tr: tr.id)
        live = self.live()
        lost = False
        if live:
            again = self.frontend.track_hands(image, [tr.hand for tr in live])
            self.stats.tracking_crops += len(live)
            for tr, hand in zip(live, again, strict=True):
                if hand.presence >= self.frontend.settings.presence_threshold:
                    self._update(tr, hand, frame, t)
                else:
                    # A hand found again later may be elsewhere: its fit starts afresh.
                    tr.active, lost, tr.params = False, True, None
                    self.stats.lost += 1
                    log.debug(
                        "frame %d: track %d lost (presence %.2f)", frame, tr.id, hand.presence
                    )
            self._drop_converged()
        live = self.live()
        due = frame - self._last_detection >= max(self.detect_every, 1)
        if len(live) < self.max_hands and (not live or lost or due):
            self._detect(image, frame, t)
        return sorted(self.live(), key=lambda tr: tr.id)

    def _detect(self, image: np.ndarray, frame: int, t: float) -> None:
        self._last_detection = frame
        self.stats.detector_calls += 1
        # The detector finds the tracked hands again too: the tile passes stop at max_hands.
        for hand in self.frontend.detect_hands(image, wanted=self.max_hands):
            live = self.live()
            if len(live) >= self.max_hands:
                break
            if live and box_iou(hand.bbox, np.stack([tr.hand.bbox for tr in live])).max() > (
                SAME_HAND_IOU
            ):
                continue
            track = self._resumable(hand, frame)
            if track is not None:
                track.active = True
                self.stats.resumed += self.track
            else:
                track = Track(
                    self._next_id,
                    hand,
                    hand,
                    frame,
                    frame,
                    memory=self._memory() if self._memory else None,
                    smoother=self._smoother() if self._smoother else None,
                )
                self._next_id += 1
                self.tracks.append(track)
                self.stats.started += 1
            self._update(track, hand, frame, t)

    def _resumable(self, hand: Hand, frame: int) -> Track | None:
        lost = [tr for tr in self.tracks if not tr.active and frame - tr.last <= self.patience]
        if not lost:
            return None
        iou = box_iou(hand.bbox, np.stack([tr.hand.bbox for tr in lost]))
        best = int(np.argmax(iou))
        return lost[best] if iou[best] > RESUME_IOU else None

    def _drop_converged(self) -> None:
        """Of two live tracks on one hand (their crops slid onto the same hand), the younger
        one goes."""
        for tr in sorted(self.live(), key=lambda tr: -tr.id):
            others = [o for o in self.live() if o is not tr]
            if others and box_iou(tr.hand.bbox, np.stack([o.hand.bbox for o in others])).max() > (
                DUPLICATE_TRACK_IOU
            ):
                tr.active = False
                log.debug("track %d merged into an older one", tr.id)

    def _update(self, track: Track, hand: Hand, frame: int, t: float) -> None:
        track.frames += 1
        track.right_score_mean += (hand.right_score - track.right_score_mean) / track.frames
        side = self.side or ("right" if track.right_score_mean >= 0.5 else "left")
        keypoints, world = hand.keypoints, hand.world_landmarks
        if track.smoother is not None:
            keypoints, world = track.smoother.smooth_keypoints(keypoints, world, t, track.box_side)
        landmarks = hand.landmarks.copy()
        landmarks[:, :2] = keypoints
        track.hand, track.last = hand, frame
        track.smoothed = replace(
            hand, keypoints=keypoints, landmarks=landmarks, world_landmarks=world, side=side
        )

    def warm_start(self, track: Track) -> HandParams | None:
        """The fit's start for `track` this frame: its last fit, when that fit was good and
        of the same side; else None (the keypoint regressor's start)."""
        if track.params is None or track.params_side != track.smoothed.side:
            return None
        return track.params

    @staticmethod
    def remember_fit(
        track: Track, params: HandParams | None, side: str, residual_box: float
    ) -> None:
        """Keep a fit's parameters as the track's next start, if the fit was good."""
        good = (
            params is not None
            and np.isfinite(residual_box)
            and (residual_box < WARM_START_RESIDUAL)
        )
        track.params, track.params_side = (params, side) if good else (None, None)
