"""Markings remembered from earlier frames, moved with our own motion.

One frame cannot say where on a bend the robot is. The camera sees the ground from 7 cm ahead of
it up; on a right bend (lane radius 0.18 m) most of what it sees is already past the bend, and a
few dash centres fit about as well with the robot turned and the arc ending sooner as with it
straight and the arc running on (docs/lane.md: 24 deg median heading error on curve tiles). The
markings beside and just behind the robot settle it, and the camera saw them a moment ago. So
each frame's ground points are kept, moved by the motion dead-reckoned from our own commands
(shared/ego_motion.py), and those the camera can no longer see are fitted together with what it
sees now: the fit then spans the robot instead of starting ahead of it.

- Only a frame's points that its lane fit explains are remembered: not a cross street's lines,
  not a frame with no estimate.
- A frame's points are remembered when we have driven ``keyframe_m`` since the last ones: a
  robot standing still adds nothing twice.
- Points are forgotten after ``keep_m`` of driving or ``keep_s``: dead reckoning drifts.
- What is in view now is not recalled: the frame's own points stand for it (and an object that
  covers a marking now is not contradicted by an old sighting).
- The same dash remembered from several keyframes is recalled once: one point per marking
  offset and ``cell_m`` cell, the newest.
- Without motion (no command heard yet, a stall, a new episode) everything is forgotten.
- Remembered points weigh less than those seen now (``weight``), and where the fit with them
  leaves most of the yellow dashes seen now unexplained, the frame is fitted alone: the memory
  settles what one frame cannot, it does not overrule what the camera sees.

Pure: numpy only. The detector owns one and feeds it each frame's points and motion.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Callable, Optional

import numpy as np

from shared.ego_motion import CameraMotion


@dataclass(frozen=True)
class MemoryParams:
    enabled: bool = True
    keyframe_m: float = 0.03
    keep_m: float = 0.5
    keep_s: float = 3.0
    behind_m: float = 0.25  # farther behind the axle than this is no use to the fit
    cell_m: float = 0.03
    weight: float = 0.6  # a remembered point's weight in the fit against one seen now
    min_yellow: int = 3  # with this many yellow dashes seen now ...
    min_yellow_explained: float = 0.3  # ... the fit must explain this share of them, or the frame is alone

    @classmethod
    def from_dict(cls, d: dict) -> "MemoryParams":
        """From defaults.yaml's ``memory`` group; a key it does not know is an error that names it."""
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(d) - set(known))
        if unknown:
            raise ValueError(f"memory: unknown parameter(s) {', '.join(unknown)} (known: {', '.join(known)})")
        return cls(**{k: type(getattr(cls, k))(v) for k, v in d.items()})


@dataclass
class Markings:
    """Ground points (axle frame, x ahead, y left) with their markings' offsets and kinds, and the
    ground segments a -> b with their offsets, as the lane fit takes them."""

    points: np.ndarray
    offsets: np.ndarray
    kinds: np.ndarray
    seg_a: np.ndarray
    seg_b: np.ndarray
    seg_off: np.ndarray

    @classmethod
    def empty(cls) -> "Markings":
        return cls(np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int8), np.zeros((0, 2)), np.zeros((0, 2)),
                   np.zeros(0))

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, keep: np.ndarray) -> "Markings":
        """These points where ``keep``; the segments stay (they only start the fit)."""
        return Markings(self.points[keep], self.offsets[keep], self.kinds[keep], self.seg_a, self.seg_b,
                        self.seg_off)

    def joined(self, other: "Markings") -> "Markings":
        return Markings(np.concatenate((self.points, other.points)), np.concatenate((self.offsets, other.offsets)),
                        np.concatenate((self.kinds, other.kinds)).astype(np.int8),
                        np.concatenate((self.seg_a, other.seg_a)), np.concatenate((self.seg_b, other.seg_b)),
                        np.concatenate((self.seg_off, other.seg_off)))


class MarkingMemory:
    def __init__(self, params: MemoryParams = MemoryParams()):
        self.params = params
        self.clear()

    def clear(self) -> None:
        self._marks = Markings.empty()
        self._point_age = np.zeros((0, 2))  # (metres driven, seconds) since each point was seen
        self._seg_age = np.zeros((0, 2))
        self._since_keyframe_m = np.inf

    def __len__(self) -> int:
        return len(self._marks)

    def move(self, motion: Optional[CameraMotion]) -> None:
        """Our motion since the last frame (axle frame), or None when it is not known: forget all."""
        if motion is None:
            self.clear()
            return
        m, p = self._marks, self.params
        step = float(np.hypot(motion.x, motion.y))
        self._since_keyframe_m += step
        self._point_age = self._point_age + [step, motion.dt]
        self._seg_age = self._seg_age + [step, motion.dt]
        keep = (self._point_age[:, 0] <= p.keep_m) & (self._point_age[:, 1] <= p.keep_s)
        keep_seg = (self._seg_age[:, 0] <= p.keep_m) & (self._seg_age[:, 1] <= p.keep_s)
        self._marks = Markings(motion.point(m.points[keep]), m.offsets[keep], m.kinds[keep],
                               motion.point(m.seg_a[keep_seg]), motion.point(m.seg_b[keep_seg]),
                               m.seg_off[keep_seg])
        self._point_age, self._seg_age = self._point_age[keep], self._seg_age[keep_seg]

    def recall(self, in_view: Callable[[np.ndarray], np.ndarray]) -> Markings:
        """The remembered markings the camera cannot see now (``in_view``: (N, 2) ground points -> (N,)
        bool), one a cell, and not farther behind than ``behind_m``."""
        m, p = self._marks, self.params
        if len(m) == 0 and len(m.seg_a) == 0:
            return Markings.empty()
        use = (m.points[:, 0] >= -p.behind_m) & ~in_view(m.points)
        use &= _newest_in_cell(m.points, m.offsets, self._point_age[:, 0], p.cell_m)
        mid = 0.5 * (m.seg_a + m.seg_b)
        use_seg = (mid[:, 0] >= -p.behind_m) & ~in_view(mid)
        use_seg &= _newest_in_cell(mid, m.seg_off, self._seg_age[:, 0], p.cell_m)
        return Markings(m.points[use], m.offsets[use], m.kinds[use], m.seg_a[use_seg], m.seg_b[use_seg],
                        m.seg_off[use_seg])

    def add(self, seen: Markings) -> None:
        """This frame's markings, remembered if we have driven ``keyframe_m`` since the last ones."""
        if self._since_keyframe_m < self.params.keyframe_m or (len(seen) == 0 and len(seen.seg_a) == 0):
            return
        self._since_keyframe_m = 0.0
        self._marks = self._marks.joined(seen)
        self._point_age = np.concatenate((self._point_age, np.zeros((len(seen), 2))))
        self._seg_age = np.concatenate((self._seg_age, np.zeros((len(seen.seg_a), 2))))


def _newest_in_cell(xy: np.ndarray, offsets: np.ndarray, age_m: np.ndarray, cell_m: float) -> np.ndarray:
    """True for the newest point of each (marking offset, cell) group."""
    if len(xy) == 0:
        return np.zeros(0, bool)
    cells = np.floor(xy / cell_m).astype(np.int64)
    keys = np.column_stack((np.round(offsets * 1000).astype(np.int64), cells))
    order = np.lexsort((age_m, keys[:, 2], keys[:, 1], keys[:, 0]))  # by cell, newest first within it
    sorted_keys = keys[order]
    first = np.ones(len(order), bool)
    first[1:] = np.any(sorted_keys[1:] != sorted_keys[:-1], axis=1)
    newest = np.zeros(len(xy), bool)
    newest[order[first]] = True
    return newest
