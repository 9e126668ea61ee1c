"""Obstacles in our lane ahead, from the detectors' sightings: the latch the ``obstacle_ahead`` event reads.

A sighting is an obstacle when its label is one of ``obstacles.labels``, it is
not the leader, it stands within ``stop_m`` ahead of the camera and inside our
corridor, ``|y_m| < half_width_m``. The corridor is straight ahead in the
camera frame, not bent along the lane estimate: within 0.4 m that is the path
we are about to drive on a straight road, and on curve tiles the lane
estimate's heading is too far off (24 deg median, docs/lane.md) to bend it by.
A duckie beside the lane on a curve may therefore stop us briefly; one in the
other lane (0.23 m to the left) does not.

The latch sets once obstacles were seen in ``min_frames`` fresh frames (a
single frame is a false alarm) and releases once frames have kept coming for
``clear_s`` with none: a detector that falls silent does not release it, since
not seeing is not the same as seeing nothing. Frames are a detector's
Sightings messages, any detector, each counted once; those more than
``stale_s`` behind the lane frame (frame time) are not used.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from services.planner.params import Obstacles
from shared import schema


@dataclass(frozen=True)
class _Frame:
    tracker: str
    seq: int
    stamp: float
    nearest: Optional[schema.Sighting]  # the nearest obstacle in that frame, None: none


class ObstacleWatch:
    def __init__(self, p: Obstacles):
        self.p = p
        self.blocked = False
        self.nearest: Optional[schema.Sighting] = None  # the last obstacle seen (for logs)
        self._frames: dict[tuple[str, int], _Frame] = {}
        self._last_frame: Optional[float] = None  # stamp of the newest fresh frame
        self._last_hit: Optional[float] = None  # ... and of the newest one with an obstacle

    def is_obstacle(self, s: schema.Sighting) -> bool:
        return (s.label in self.p.labels and not s.is_leader and 0.0 < s.x_m <= self.p.stop_m
                and abs(s.y_m) < self.p.half_width_m)

    def observe(self, tracker: str, msg: schema.Sightings) -> None:
        if not self.p.enabled:
            return
        hits = [s for s in msg.objects if self.is_obstacle(s)]
        nearest = min(hits, key=lambda s: s.x_m) if hits else None
        self._frames[(tracker, msg.seq)] = _Frame(tracker, msg.seq, msg.stamp, nearest)

    def judge(self, now: float) -> None:
        """Bring the latch up to date with the frames seen by ``now`` (the lane frame's stamp)."""
        if not self.p.enabled:
            self.blocked = False
            return
        # Frames from the future (a detector ahead of the lane service) are fresh; old ones are dropped.
        self._frames = {k: f for k, f in self._frames.items() if now - f.stamp <= self.p.stale_s}
        fresh = self._frames.values()
        hits = [f for f in fresh if f.nearest is not None]
        if fresh:
            self._last_frame = max(self._last_frame or -1e9, max(f.stamp for f in fresh))
        if hits:
            newest = max(hits, key=lambda f: f.stamp)
            self._last_hit, self.nearest = max(self._last_hit or -1e9, newest.stamp), newest.nearest
        if len(hits) >= self.p.min_frames:
            self.blocked = True
        elif self.blocked and self._last_frame - self._last_hit >= self.p.clear_s:
            self.blocked = False
