"""Which of the duckiebots in view is the leader: one track, kept from frame to frame.

A detector sees every duckiebot (loop_dyn_duckiebots has others driving), and the
highest score of a frame is not the leader: a robot in the other lane may be closer
and crisper. So the tracker locks on to one and keeps to it:

- **Predicted position.** The track's ground position (camera frame, x ahead, y left)
  moves with a constant velocity, smoothed from its own past; a candidate farther
  from the prediction than the gate is not it. The gate widens with the time since
  the track was last seen, at the speed a robot can move apart from the camera.
- **Our own motion** (ego_motion.py), when the caller knows it: every stored position is moved
  into this frame's camera coordinates first, so the velocity learned is the robot's over the
  ground and the prediction holds through our own turning. The gate then grows only at
  ``gate_speed_ego_mps`` (what the leader itself may do unseen), not at ``gate_speed_mps`` (which
  must also cover our turning): on loop_dyn_duckiebots a robot in the oncoming lane took the
  leader's track 0.6 s after the leader went out of view in a bend, inside a gate grown to 0.68 m.
- **Range.** The candidate's range must be near the track's last range: range hardly
  changes between frames, while the bearing swings with our own turning (which this
  camera-frame prediction cannot know); on loop_obstacles the tracker jumped to a parked
  robot 1.2 m away as the leader, at 0.6 m, left the view in the S-bend.
- **Box overlap** with the track's last box, and **appearance**: the Bhattacharyya
  coefficient of hue/saturation histograms of the box. Among the candidates inside
  the gate the one with the least weighted cost of the three is the leader.
- **Score, two thresholds** (ByteTrack's rule): a track seen in the last frames may be continued
  by a weak detection (a leader cut by the image's side in a bend scores 0.5), but a lock, and a
  track found again after ``refind_after_s`` unseen, take a strong one (``strong_score``). On
  regress_4way_adam the leader left the view in a left turn, and a traffic sign that DOLO scored
  0.4 to 0.6 "duckiebot", at the leader's range, took over the track; the follower stopped behind
  the sign for good while the leader, scored 0.99, drove on.
- **Confirmation** (SORT's tentative tracks): a lock is only reported once the new track has been
  continued by ``confirm_hits`` strong detections in all, none more than ``refind_after_s`` after the
  last. On udem1 one frame's false "duckiebot" (0.68) 1 m ahead took the lost leader's place, and the
  follower steered left at it off the road; a real robot coming into view scores high frame after frame.
- **Acquisition.** Within ``memory_s`` of losing the track, only a candidate at the
  lost one's range (the range gate) is taken, the nearest in range: a parked robot
  that comes into view in the bend where the leader vanished is not the leader. With no recent track, the candidate
  nearest where a leader is expected (``expect_x_m`` ahead, in our lane) wins.

The events go into the Target: "acquired" on a lock (the first, or the lost one found
again), "switched" on a lock after the memory ran out while there had been a track
(it may be another robot), "lost" once when the track has gone unseen for
``lost_after_s``.

Pure numpy: no image, no bus. The caller gives each candidate's ground point, box
and histogram (the DOLO estimator computes them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from services.tracker.estimator import float_group
from shared.ego_motion import CameraMotion


@dataclass(frozen=True)
class AssociationParams:
    gate_m: float = 0.20  # a candidate this far from the prediction may still be the track ...
    gate_speed_mps: float = 0.8  # ... and the gate grows by this per second unseen
    gate_speed_ego_mps: float = 0.2  # ... or by this, when our own motion is known (it is compensated)
    lost_after_s: float = 0.7  # unseen this long (sim time): the track is dropped
    memory_s: float = 2.0  # this long after a track was dropped, only a robot at its range is taken
    expect_x_m: float = 0.45  # acquisition: where a leader is expected, ahead of the camera ...
    expect_y_m: float = 0.0  # ... and to the left (0: in line)
    acquire_max_m: float = 1.5  # no lock on a candidate farther than this from the expected place
    weight_position: float = 1.0  # cost weights: distance to the prediction over the gate ...
    weight_overlap: float = 0.5  # ... 1 - IoU with the last box ...
    weight_appearance: float = 0.5  # ... 1 - Bhattacharyya coefficient of the histograms
    # Range (camera to robot) barely changes from frame to frame whatever we do, while bearing swings
    # with our own turning, which the camera-frame prediction cannot know: a candidate whose range is
    # off the track's last range by more than this, growing with the time unseen, is not it.
    range_gate_m: float = 0.08
    range_rate_mps: float = 0.35
    # ... or by this when our own motion is compensated: the prediction then carries the robot on at its
    # own speed, and only a change of that speed (braking, a stop) is unknown.
    range_rate_ego_mps: float = 0.20
    strong_score: float = 0.65  # a lock, or a track found again after refind_after_s unseen, needs this score
    refind_after_s: float = 0.1  # about 3 frames at 30 Hz
    confirm_hits: int = 3  # strong detections of a new track, in a row (gaps up to refind_after_s), before its lock
    velocity_smoothing: float = 0.5  # new velocity = this * measured + (1 - this) * old
    # With our motion compensated the velocity is the robot's over the ground, which changes slowly, while a
    # frame-to-frame difference of 1.5 cm noise is 0.45 m/s at 30 Hz: smoothed harder, and extrapolated for
    # at most predict_max_s.
    velocity_smoothing_ego: float = 0.1
    predict_max_s: float = 0.7
    max_speed_mps: float = 1.5  # a measured velocity above this is a mismatch, not motion: not learned

    @classmethod
    def from_params(cls, group: Optional[dict]) -> "AssociationParams":
        return float_group(cls, group, "association")


def _grown(track: "_Track", stamp: float, base: float, rate: float, rate_ego: float) -> float:
    """A gate of ``base`` grown by ``rate`` per second the track has been unseen, or by ``rate_ego`` when our own
    motion is compensated (only the robot's own is then unknown)."""
    return base + (rate_ego if track.compensated else rate) * max(0.0, stamp - track.seen_at)


@dataclass
class Candidate:
    """One duckiebot in this frame, as association sees it."""

    ground_xy: np.ndarray  # (2,) camera frame, x ahead, y left
    box: np.ndarray  # (4,) x0, y0, x1, y1 px
    histogram: Optional[np.ndarray] = None  # normalised to sum 1; None: appearance not used
    score: float = 1.0  # the detector's; 1: the caller has no score (every threshold passes)


@dataclass
class _Track:
    id: int
    xy: np.ndarray
    velocity: np.ndarray
    box: np.ndarray
    histogram: Optional[np.ndarray]
    seen_at: float
    first_seen: float = 0.0
    hits: int = 1
    # Every frame since the last fix came with our motion: xy is that fix moved with us, the velocity is
    # over the ground, and the range gates compare with the prediction.
    compensated: bool = False

    def predicted(self, stamp: float, horizon_s: float) -> np.ndarray:
        """Where it is now: the last fix carried on at its velocity (a compensated track for at most
        ``horizon_s``)."""
        unseen = max(0.0, stamp - self.seen_at)
        return self.xy + self.velocity * (min(horizon_s, unseen) if self.compensated else unseen)

    def move_with(self, motion: CameraMotion) -> None:
        self.xy, self.velocity = motion.point(self.xy), motion.vector(self.velocity)

    def reference(self, stamp: float, horizon_s: float) -> np.ndarray:
        """Where the range gates measure from: the prediction when our motion is compensated, else the last
        fix (its bearing is unknown after our turning, but its range hardly changes)."""
        return self.predicted(stamp, horizon_s) if self.compensated else self.xy


@dataclass(frozen=True)
class Decision:
    index: Optional[int]  # which candidate is the leader; None: none this frame
    track_id: int  # 0 until the first lock
    event: str  # "", "acquired", "switched", "lost"


def iou(a: np.ndarray, b: np.ndarray) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


def similarity(p: Optional[np.ndarray], q: Optional[np.ndarray]) -> float:
    """Bhattacharyya coefficient of two normalised histograms, 1 identical; 1 when either is missing
    (no appearance evidence costs nothing)."""
    if p is None or q is None:
        return 1.0
    return float(np.sum(np.sqrt(np.clip(p, 0, None) * np.clip(q, 0, None))))


class LeaderAssociation:
    def __init__(self, params: AssociationParams = AssociationParams()):
        self.params = params
        self._track: Optional[_Track] = None
        self._tentative: Optional[_Track] = None  # a new track, not yet confirmed (no lock reported)
        self._dropped: Optional[_Track] = None  # the last track, kept ``memory_s`` after it was lost
        self._next_id = 1
        self._motion_known = False  # this update came with our own motion

    def reset(self) -> None:
        self._track, self._tentative, self._dropped = None, None, None

    @property
    def track_id(self) -> int:
        return self._track.id if self._track else 0

    def update(self, candidates: Sequence[Candidate], stamp: float,
               motion: Optional[CameraMotion] = None) -> Decision:
        """``motion``: the camera's motion since the last update (ego_motion.CameraMotion), None: unknown."""
        p = self.params
        track = self._track
        latest = track or self._tentative
        if latest is not None and stamp < latest.seen_at:
            self.reset()  # time went backwards: a new episode
            track = None
        self._motion_known = motion is not None
        for kept in (self._track, self._tentative, self._dropped):
            if kept is None:
                continue
            if motion is None:
                kept.compensated = False
            else:
                kept.move_with(motion)
        if track is not None:
            index = self._follow(track, candidates, stamp)
            if index is not None:
                self._learn(track, candidates[index], stamp)
                return Decision(index, track.id, "")
            if stamp - track.seen_at < p.lost_after_s:
                return Decision(None, track.id, "")
            self._dropped, self._track = track, None
            return Decision(None, track.id, "lost")
        index = self._confirm(candidates, stamp)
        if index is None or self._tentative.hits < max(1, p.confirm_hits):  # an index comes with a tentative
            return Decision(None, 0, "")
        self._track, self._tentative = self._tentative, None
        dropped = self._dropped
        recent = dropped is not None and self._track.first_seen - dropped.seen_at <= p.memory_s
        event = "switched" if dropped is not None and not recent else "acquired"
        self._track.id = self._next_id
        self._next_id += 1
        self._dropped = None
        return Decision(index, self._track.id, event)

    def _confirm(self, candidates: Sequence[Candidate], stamp: float) -> Optional[int]:
        """Continue the tentative track with a strong detection, or start one; the candidate taken."""
        p = self.params
        tentative = self._tentative
        if tentative is not None and stamp - tentative.seen_at > p.refind_after_s:
            tentative = self._tentative = None  # not seen again in time: one frame's mistake
        if tentative is not None:
            index = self._follow(tentative, candidates, stamp, min_score=p.strong_score)
            if index is not None:
                self._learn(tentative, candidates[index], stamp)
                tentative.hits += 1
            return index
        index = self._acquire(candidates, stamp)
        if index is not None:
            chosen = candidates[index]
            self._tentative = _Track(0, np.asarray(chosen.ground_xy, float).copy(), np.zeros(2),
                                     np.asarray(chosen.box, float).copy(), chosen.histogram, stamp, first_seen=stamp,
                                     compensated=self._motion_known)
        return index

    def _follow(self, track: _Track, candidates: Sequence[Candidate], stamp: float,
                min_score: Optional[float] = None) -> Optional[int]:
        p = self.params
        predicted = track.predicted(stamp, p.predict_max_s)
        unseen = max(0.0, stamp - track.seen_at)
        gate = self._gate(track, stamp)
        if min_score is None:
            min_score = p.strong_score if unseen > p.refind_after_s else -math.inf
        best, best_cost = None, math.inf
        for i, c in enumerate(candidates):
            offset = float(np.linalg.norm(np.asarray(c.ground_xy) - predicted))
            if offset > gate or c.score < min_score or not self._range_ok(track, c, stamp):
                continue
            cost = (p.weight_position * offset / gate + p.weight_overlap * (1.0 - iou(track.box, c.box))
                    + p.weight_appearance * (1.0 - similarity(track.histogram, c.histogram)))
            if cost < best_cost:
                best, best_cost = i, cost
        return best

    def _acquire(self, candidates: Sequence[Candidate], stamp: float) -> Optional[int]:
        p = self.params
        dropped = self._dropped
        if dropped is not None and stamp - dropped.seen_at <= p.memory_s and dropped.compensated:
            # Our own motion is known: the lost robot is where its prediction says, within the gate, as a
            # track is (a robot across the road at the same range is not it), and the nearest one wins.
            predicted = dropped.predicted(stamp, p.predict_max_s)
            offsets = [float(np.linalg.norm(np.asarray(c.ground_xy) - predicted)) if self._range_ok(dropped, c, stamp)
                       else np.inf for c in candidates]
            reach = self._gate(dropped, stamp)
        elif dropped is not None and stamp - dropped.seen_at <= p.memory_s:
            # Where it went in the image depends on our own turning, which we do not know; how far away it
            # is hardly does: the one at the lost track's range, if any is near enough.
            last = float(np.linalg.norm(dropped.xy))
            offsets = [abs(float(np.linalg.norm(c.ground_xy)) - last) if self._range_ok(dropped, c, stamp)
                       else np.inf for c in candidates]
            reach = np.inf
        else:
            expected = np.array([p.expect_x_m, p.expect_y_m])
            offsets = [float(np.linalg.norm(np.asarray(c.ground_xy) - expected)) for c in candidates]
            reach = p.acquire_max_m
        offsets = [o if c.score >= p.strong_score else np.inf for o, c in zip(offsets, candidates)]
        if not offsets or not np.isfinite(min(offsets)) or min(offsets) > reach:
            return None
        return int(np.argmin(offsets))

    def _gate(self, track: _Track, stamp: float) -> float:
        """How far from its prediction a candidate may be and still be ``track``: growing while it is unseen,
        more slowly when our own motion is compensated (only the robot's own motion is then unknown)."""
        p = self.params
        return _grown(track, stamp, p.gate_m, p.gate_speed_mps, p.gate_speed_ego_mps)

    def _range_ok(self, track: _Track, c: Candidate, stamp: float) -> bool:
        p = self.params
        allowed = _grown(track, stamp, p.range_gate_m, p.range_rate_mps, p.range_rate_ego_mps)
        reference = track.reference(stamp, p.predict_max_s)
        return abs(float(np.linalg.norm(c.ground_xy)) - float(np.linalg.norm(reference))) <= allowed

    def _learn(self, track: _Track, c: Candidate, stamp: float) -> None:
        p = self.params
        xy = np.asarray(c.ground_xy, float)
        dt = stamp - track.seen_at
        if dt > 1e-6:
            measured = (xy - track.xy) / dt
            if float(np.linalg.norm(measured)) <= p.max_speed_mps:
                k = p.velocity_smoothing_ego if track.compensated else p.velocity_smoothing
                track.velocity = k * measured + (1 - k) * track.velocity
        track.xy, track.box, track.seen_at = xy.copy(), np.asarray(c.box, float).copy(), stamp
        track.compensated = self._motion_known
        if c.histogram is not None:
            # A slow blend: the robot's look changes with its pose and the light, but not from frame to frame.
            track.histogram = c.histogram if track.histogram is None else 0.8 * track.histogram + 0.2 * c.histogram
