"""What the leader did at each intersection, and the queue of actions the follower owes.

The leader is tracked in the follower's odometry frame: its position is the
follower's pose plus the measured (distance, bearing), its heading the
follower's heading plus the measured relative yaw. A stop line the follower
sees fixes an intersection in that frame (its position, and the road direction
= follower heading - lane heading). Once the leader's position has passed that
line, its heading change relative to the road direction is sampled; the
manoeuvre is decided over a window of samples, not one frame:

- LEFT / RIGHT when the median of the last ``window`` samples is past
  +/- ``turn_rad`` (a left turn reaches +90 deg, a right one -90 deg);
- STRAIGHT when the leader has gone ``straight_m`` past the line with the
  median within +/- ``straight_rad``;
- if the leader vanishes first (a right turn leaves the camera's view
  quickly), the samples it left decide with the looser ``lost_turn_rad``;
  turned less, nothing is decided until it is seen again, or until the
  follower is at the line, where its last bearing decides (gone off the
  left edge: LEFT).

A curve has no stop line, so it never feeds the queue. The decision is queued;
the follower pops it when it reaches that stop line.
"""

from __future__ import annotations

import collections
import math
import statistics
from dataclasses import dataclass
from typing import Optional

from services.planner.turns import LEFT, RIGHT, STRAIGHT
from shared.geometry import wrap_angle
from shared.odometry import Pose


class ActionQueue:
    """Pending intersection actions, oldest first; bounded so a runaway detector cannot grow it."""

    def __init__(self, max_len: int = 8):
        self._items: collections.deque[str] = collections.deque(maxlen=max_len)

    def push(self, action: str) -> None:
        if action not in (LEFT, RIGHT, STRAIGHT):
            raise ValueError(f"not an action: {action!r}")
        self._items.append(action)

    def pop(self) -> Optional[str]:
        return self._items.popleft() if self._items else None

    def peek(self) -> Optional[str]:
        return self._items[0] if self._items else None

    def items(self) -> list[str]:
        return list(self._items)

    def __len__(self) -> int:
        return len(self._items)


@dataclass
class _Sample:
    t: float
    x: float
    y: float
    heading: float
    bearing: float


@dataclass
class _Intersection:
    x: float  # stop line point, odometry frame
    y: float
    road_heading: float
    decided: Optional[str] = None
    seen_t: Optional[float] = None  # frame time of the latest sighting
    entered_at: Optional[float] = None  # frame time the leader was first seen past the line
    popped: bool = False


class ManoeuvreDetector:
    def __init__(self, queue: ActionQueue, turn_rad: float = math.radians(40), straight_rad: float = math.radians(20),
                 lost_turn_rad: float = math.radians(20), straight_m: float = 0.25, window: int = 5,
                 min_samples: int = 3, history_s: float = 3.0, lost_s: float = 0.3, same_line_m: float = 0.25,
                 edge_bearing_rad: float = math.radians(20), same_line_s: float = 10.0,
                 camera_forward_m: float = 0.0):
        self.queue = queue
        self.turn_rad, self.straight_rad, self.lost_turn_rad = turn_rad, straight_rad, lost_turn_rad
        self.straight_m, self.window, self.min_samples = straight_m, window, min_samples
        self.history_s, self.lost_s, self.same_line_m = history_s, lost_s, same_line_m
        self.edge_bearing_rad = edge_bearing_rad
        self.same_line_s = same_line_s
        self.camera_forward_m = camera_forward_m  # tracker fixes are from the camera, poses are the axle's
        # Leader samples this far before the line give its heading there (short: a bend may end at the line).
        self.approach_window_m = 0.06
        self._samples: collections.deque[_Sample] = collections.deque()
        self._lines: list[_Intersection] = []
        self.decisions: list[str] = []  # every decision, in order (for logs and tests)
        self.last_was_default = False  # force() had no evidence and took the default

    # --- inputs ------------------------------------------------------------

    def observe_stop_line(self, pose: Pose, distance_ahead_m: float, lane_heading_rad: float,
                          lateral_offset_m: float, same_as_last: bool = False, t: Optional[float] = None) -> None:
        """A stop line ``distance_ahead_m`` ahead of the axle, seen from ``pose``.

        ``same_as_last``: the caller's countdown says this is the line it saw
        last frame; then the newest sighting replaces the line's position and
        road direction (closer sightings are the accurate ones, and the first
        one may have come from the end of a curve).
        """
        road = wrap_angle(pose.theta - lane_heading_rad)
        # The point on the right-lane centre where the line is: ahead along the road, back to the centre.
        x = pose.x + distance_ahead_m * math.cos(road) + lateral_offset_m * math.sin(road)
        y = pose.y + distance_ahead_m * math.sin(road) - lateral_offset_m * math.cos(road)
        open_lines = [line for line in self._lines if not line.popped]
        if same_as_last and open_lines:
            line = open_lines[-1]
            line.x, line.y, line.road_heading, line.seen_t = x, y, road, t
            return
        for line in self._lines:
            # One we know (perhaps one just passed). Odometry is good enough that a loop brings us back
            # to the same place: a line passed long ago is a new visit, not the same sighting.
            recent = t is None or line.seen_t is None or t - line.seen_t <= self.same_line_s
            if recent and math.hypot(line.x - x, line.y - y) <= self.same_line_m:
                line.seen_t = t if t is not None else line.seen_t
                return
        self._lines.append(_Intersection(x, y, road, seen_t=t))
        del self._lines[:-6]

    def observe_leader(self, t: float, pose: Pose, distance_m: float, bearing_rad: float, yaw_rad: float) -> None:
        lx, ly = pose.to_world(self.camera_forward_m + distance_m * math.cos(bearing_rad),
                               distance_m * math.sin(bearing_rad))
        self._samples.append(_Sample(t, lx, ly, wrap_angle(pose.theta + yaw_rad), bearing_rad))
        while self._samples and t - self._samples[0].t > self.history_s:
            self._samples.popleft()

    # --- decisions ---------------------------------------------------------

    def update(self, t: float) -> Optional[str]:
        """Decide for the oldest undecided line if the evidence is in; returns the action queued."""
        for line in self._lines:
            if line.decided is None and not line.popped:
                action = self._decide(line, t, forced=False)
                if action:
                    return self._queue(line, action)
                return None  # lines are passed in order: a later one waits for this one
        return None

    def force(self, t: float, default: str) -> str:
        """At the stop line with nothing decided: decide now from what there is, else ``default``."""
        for line in self._lines:
            if line.decided is None and not line.popped:
                decided = self._decide(line, t, forced=True)
                self.last_was_default = decided is None
                return self._queue(line, decided or default)
        self.last_was_default = True
        self.queue.push(default)
        self.decisions.append(default)
        return default

    def line_passed(self) -> None:
        """The follower took the oldest line: it will not be sampled again."""
        for line in self._lines:
            if not line.popped:
                line.popped = True
                if line.decided is None:
                    line.decided = "?"  # passed without a decision: never decide it late
                break
        # Passed lines are kept a while so that sighting them again matches them, not a new one.
        del self._lines[:-4]

    def leader_at_line(self) -> Optional[tuple[float, float, float]]:
        """Where the leader crossed the next line and which way it was going: (x, y, heading), odometry frame.

        The leader drives the lane centre, so this is the intersection's entry pose, and much better
        than our lane estimate right at the line (often invalid there, or tens of degrees off)."""
        for line in self._lines:
            if not line.popped:
                c, s = math.cos(line.road_heading), math.sin(line.road_heading)
                near = [smp for smp in self._samples
                        if abs((smp.x - line.x) * c + (smp.y - line.y) * s) <= self.approach_window_m]
                if len(near) < 2:
                    return None
                h0 = near[0].heading
                heading = wrap_angle(h0 + statistics.median(wrap_angle(smp.heading - h0) for smp in near))
                return (statistics.median(smp.x for smp in near), statistics.median(smp.y for smp in near), heading)
        return None

    def pending_lines(self) -> int:
        return sum(1 for line in self._lines if line.decided is None and not line.popped)

    def _queue(self, line: _Intersection, action: str) -> str:
        line.decided = action
        self.queue.push(action)
        self.decisions.append(action)
        return action

    def _past_line(self, line: _Intersection) -> list[tuple[_Sample, float, float]]:
        """Samples of the leader past the line: (sample, along-road metres past it, heading change).

        The heading change is measured from the leader's own heading as it reached the line when we
        saw that (the road direction from our lane estimate is off by tens of degrees when the line
        comes right after a bend); from the lane's road direction otherwise."""
        c, s = math.cos(line.road_heading), math.sin(line.road_heading)
        out, before = [], []
        for smp in self._samples:
            along = (smp.x - line.x) * c + (smp.y - line.y) * s
            if along >= 0.0:
                out.append((smp, along, smp.heading))
            elif along >= -self.approach_window_m:
                before.append(smp.heading)
        ref = line.road_heading
        if len(before) >= 2:
            ref = wrap_angle(line.road_heading + statistics.median(wrap_angle(h - line.road_heading) for h in before))
        return [(smp, along, wrap_angle(h - ref)) for smp, along, h in out]

    def _decide(self, line: _Intersection, t: float, forced: bool) -> Optional[str]:
        past = self._past_line(line)
        if past and line.entered_at is None:
            line.entered_at = past[0][0].t
        if len(past) < self.min_samples:
            if forced and past:
                return self._by_bearing(past[-1][0].bearing)
            return None
        # The samples since the leader was last out of view: across a gap the ones before it are stale (seen
        # again turned 50 deg, a window still holding four from before the gap read straight on).
        run = len(past)
        while run > 1 and past[run - 1][0].t - past[run - 2][0].t <= self.lost_s:
            run -= 1
        since_gap = past[run - 1:]
        if len(since_gap) < self.min_samples and not forced:
            return None  # seen again only just now: wait for a few frames of it (at the line: all we have)
        recent = [dpsi for _, _, dpsi in (since_gap if len(since_gap) >= self.min_samples else past)[-self.window:]]
        med = statistics.median(recent)
        if med >= self.turn_rad:
            return LEFT
        if med <= -self.turn_rad:
            return RIGHT
        furthest = max(along for _, along, _ in past)
        if furthest >= self.straight_m and abs(med) <= self.straight_rad:
            return STRAIGHT
        last_t = past[-1][0].t
        if forced or t - last_t > self.lost_s:
            # The leader left the view (or we are out of time) mid-manoeuvre: turned enough, it turned (a
            # right turn leaves the view quickly). Turned little, nothing is decided until it is seen again
            # or we are at the line (forced): a LEFT has turned under 20 deg 0.13 m past the line, and a
            # marker lost there for a moment was called STRAIGHT (tests/test_e2e.py with ArUco alone).
            if med >= self.lost_turn_rad:
                return LEFT
            if med <= -self.lost_turn_rad:
                return RIGHT
            return self._by_bearing(past[-1][0].bearing) if forced else None
        return None

    def _by_bearing(self, bearing: float) -> str:
        if bearing >= self.edge_bearing_rad:
            return LEFT
        if bearing <= -self.edge_bearing_rad:
            return RIGHT
        return STRAIGHT
