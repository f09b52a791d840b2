"""service.batch.tracking on a scripted front end: the detector runs only when needed, a hand
keeps its id while tracked and when it comes back soon near where it was lost, a new hand
gets a new id, two tracks on one hand become one, and the side is the mean handedness."""

from dataclasses import dataclass, field

import numpy as np

from handtex.frontend.pipeline import FrontEndSettings, Hand
from handtex.frontend.roi import RotatedRect
from service.batch.tracking import HandTracker

DT = 1.0 / 30.0


def hand_at(x: float, y: float, presence: float = 0.9, right: float = 0.9) -> Hand:
    """A 21-keypoint hand spread over a 100 px box at (x, y)."""
    grid = np.stack(np.meshgrid(np.linspace(0, 100, 7), np.linspace(0, 100, 3)), -1)
    kp = grid.reshape(-1, 2) + [x, y]
    return Hand(
        kp,
        np.concatenate([kp, np.zeros((21, 1))], 1),
        np.zeros((21, 3)),
        presence,
        right,
        "right",
        RotatedRect(x + 50, y + 50, 200, 200),
    )


@dataclass
class ScriptedFrontEnd:
    """Per frame: the hands the detector finds, and where each tracked hand is read again
    (a dict from the previous keypoint box's x to the new hand, None when it is gone)."""

    detections: dict[int, list[Hand]] = field(default_factory=dict)
    moves: dict[int, dict[float, Hand | None]] = field(default_factory=dict)
    settings: FrontEndSettings = field(default_factory=FrontEndSettings)
    frame: int = 0
    detector_frames: list[int] = field(default_factory=list)

    def detect_hands(self, image, side=None, wanted=None):
        assert wanted is not None  # the tracker says how many hands it tracks at most
        self.detector_frames.append(self.frame)
        return list(self.detections.get(self.frame, []))

    def track_hands(self, image, previous, side=None):
        moves = self.moves.get(self.frame, {})
        out = []
        for prev in previous:
            x = float(prev.keypoints[0, 0])
            new = moves.get(x, prev)
            out.append(new if new is not None else hand_at(x, 0.0, presence=0.1))
        return out


def run(front, frames, **kwargs):
    tracker = HandTracker(front, **kwargs)
    ids = []
    for i in range(frames):
        front.frame = i
        ids.append([tr.id for tr in tracker.step(None, i, i * DT)])
    return tracker, ids


def test_detector_only_until_found_then_every_k_frames_while_below_max():
    front = ScriptedFrontEnd(detections={2: [hand_at(0, 0)]})
    tracker, ids = run(front, 12, max_hands=2, detect_every=5)
    assert ids[:2] == [[], []] and all(i == [0] for i in ids[2:])
    assert front.detector_frames == [0, 1, 2, 7]  # nothing, nothing, found; then 5 later
    assert tracker.stats.tracking_crops == 9


def test_no_detector_while_max_hands_are_tracked():
    front = ScriptedFrontEnd(detections={0: [hand_at(0, 0)]})
    tracker, ids = run(front, 40, max_hands=1, detect_every=5)
    assert front.detector_frames == [0]
    assert tracker.stats.detector_calls == 1


def test_a_lost_hand_found_again_nearby_keeps_its_id_a_far_one_is_new():
    front = ScriptedFrontEnd(
        detections={0: [hand_at(0, 0)], 4: [hand_at(5, 0)], 9: [hand_at(400, 0)]},
        moves={3: {0.0: None}, 8: {5.0: None}},
    )
    tracker, ids = run(front, 11, max_hands=1, detect_every=100, patience=15)
    assert ids[2] == [0] and ids[3] == [] and ids[4] == [0]  # lost at 3, resumed at 4
    assert ids[8] == [] and ids[9] == [1]  # lost at 8, a hand far away at 9: new id
    assert tracker.stats.resumed == 1 and tracker.stats.started == 2


def test_a_hand_over_a_tracked_one_is_not_a_second_track():
    front = ScriptedFrontEnd(detections={0: [hand_at(0, 0)], 5: [hand_at(2, 1), hand_at(300, 0)]})
    _, ids = run(front, 7, max_hands=2, detect_every=5)
    assert ids[4] == [0] and ids[5] == [0, 1]


def test_two_tracks_sliding_onto_one_hand_become_one():
    front = ScriptedFrontEnd(
        detections={0: [hand_at(0, 0), hand_at(300, 0)]}, moves={3: {300.0: hand_at(3, 0)}}
    )
    _, ids = run(front, 5, max_hands=2, detect_every=100)
    assert ids[2] == [0, 1] and ids[3] == [0]


def test_side_is_the_mean_handedness():
    front = ScriptedFrontEnd(
        detections={0: [hand_at(0, 0, right=0.9)]}, moves={1: {0.0: hand_at(0, 0, right=0.3)}}
    )
    tracker, _ = run(front, 2, max_hands=1)
    assert tracker.live()[0].smoothed.side == "right"  # mean 0.6
    imposed, _ = run(ScriptedFrontEnd(detections={0: [hand_at(0, 0)]}), 1, side="left")
    assert imposed.live()[0].smoothed.side == "left"


def test_without_tracking_the_detector_runs_every_frame_and_ids_hold():
    hands = {i: [hand_at(2.0 * i, 0)] for i in range(6)}
    front = ScriptedFrontEnd(detections=hands)
    tracker, ids = run(front, 6, max_hands=1, track=False)
    assert front.detector_frames == list(range(6))
    assert ids == [[0]] * 6 and tracker.stats.tracking_crops == 0
