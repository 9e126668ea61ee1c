"""Paths through a Duckietown intersection (cubic Bézier curves) and pure pursuit along them.

Intersection frame: origin on the right-lane centre at the tile's entry edge,
x along the approach direction, y to the left. The tile is ``tile_m`` square;
the road centre line (yellow) runs ``lane_offset_m`` to the left of the origin,
so the tile's centre is at (tile/2, lane_offset). Exits, on the right-lane
centre of the exit road:

- STRAIGHT: (tile, 0), heading 0
- LEFT:     (tile/2 + c, tile/2 + c), heading +pi/2  (radius about tile/2 + c)
- RIGHT:    (tile/2 - c, -(tile/2 - c)), heading -pi/2 (radius about tile/2 - c)

with c = lane_offset_m. These are the same curves gym-duckietown uses for its
lane centres in 4-way tiles (0.20 tile off the centre line).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared.odometry import Pose

LEFT, RIGHT, STRAIGHT = "LEFT", "RIGHT", "STRAIGHT"
ACTIONS = (LEFT, RIGHT, STRAIGHT)

# A cubic Bézier with handles of this fraction of the radius is within 0.03%
# of a quarter circle.
QUARTER_CIRCLE_HANDLE = 4.0 * (math.sqrt(2.0) - 1.0) / 3.0

Point = tuple[float, float]


@dataclass(frozen=True)
class Bezier:
    p0: Point
    p1: Point
    p2: Point
    p3: Point

    def point(self, t: float) -> Point:
        u = 1.0 - t
        a, b, c, d = u * u * u, 3 * u * u * t, 3 * u * t * t, t * t * t
        return (a * self.p0[0] + b * self.p1[0] + c * self.p2[0] + d * self.p3[0],
                a * self.p0[1] + b * self.p1[1] + c * self.p2[1] + d * self.p3[1])

    def tangent(self, t: float) -> Point:
        u = 1.0 - t
        a, b, c = 3 * u * u, 6 * u * t, 3 * t * t
        return (a * (self.p1[0] - self.p0[0]) + b * (self.p2[0] - self.p1[0]) + c * (self.p3[0] - self.p2[0]),
                a * (self.p1[1] - self.p0[1]) + b * (self.p2[1] - self.p1[1]) + c * (self.p3[1] - self.p2[1]))

    def second(self, t: float) -> Point:
        u = 1.0 - t
        return (6 * u * (self.p2[0] - 2 * self.p1[0] + self.p0[0]) + 6 * t * (self.p3[0] - 2 * self.p2[0] + self.p1[0]),
                6 * u * (self.p2[1] - 2 * self.p1[1] + self.p0[1]) + 6 * t * (self.p3[1] - 2 * self.p2[1] + self.p1[1]))

    def curvature(self, t: float) -> float:
        """Signed curvature, + turning left."""
        dx, dy = self.tangent(t)
        ddx, ddy = self.second(t)
        speed = math.hypot(dx, dy)
        return (dx * ddy - dy * ddx) / (speed ** 3) if speed > 1e-9 else 0.0

    def heading(self, t: float) -> float:
        dx, dy = self.tangent(t)
        return math.atan2(dy, dx)

    def sample(self, n: int) -> list[Point]:
        return [self.point(i / (n - 1)) for i in range(n)]


def intersection_curve(action: str, tile_m: float, lane_offset_m: float) -> Bezier:
    """The path for ``action`` in the intersection frame (see the module docstring)."""
    c = lane_offset_m
    if action == STRAIGHT:
        return Bezier((0.0, 0.0), (tile_m / 3, 0.0), (2 * tile_m / 3, 0.0), (tile_m, 0.0))
    if action == LEFT:
        r = tile_m / 2 + c
        h = QUARTER_CIRCLE_HANDLE * r
        return Bezier((0.0, 0.0), (h, 0.0), (r, r - h), (r, r))
    if action == RIGHT:
        r = tile_m / 2 - c
        h = QUARTER_CIRCLE_HANDLE * r
        return Bezier((0.0, 0.0), (h, 0.0), (r, -(r - h)), (r, -r))
    raise ValueError(f"unknown action {action!r}; expected one of {ACTIONS}")


def path_length(points: list[Point]) -> float:
    return sum(math.dist(a, b) for a, b in zip(points, points[1:]))


def _resample(points: list[Point], spacing: float) -> list[Point]:
    """Points evenly spaced along a polyline, so pure pursuit's look-ahead is in metres."""
    out = [points[0]]
    carry = 0.0
    for a, b in zip(points, points[1:]):
        seg = math.dist(a, b)
        if seg <= 0:
            continue
        pos = spacing - carry
        while pos <= seg:
            f = pos / seg
            out.append((a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])))
            pos += spacing
        carry = seg - (pos - spacing)
    if math.dist(out[-1], points[-1]) > 1e-9:
        out.append(points[-1])
    return out


@dataclass
class Path:
    """A polyline in the odometry frame with the exit heading at its end."""

    points: list[Point]
    end_heading: float
    action: str

    @property
    def length(self) -> float:
        return path_length(self.points)


def plan_through(action: str, entry: Pose, lead_in_m: float, tile_m: float, lane_offset_m: float,
                 run_out_m: float = 0.0, spacing_m: float = 0.01) -> Path:
    """The path for ``action`` in the odometry frame.

    ``entry`` is the pose (odometry frame) of the intersection frame's origin;
    the path starts ``lead_in_m`` before it on the approach line, then follows
    the Bézier curve, then ``run_out_m`` of straight on the exit heading (so
    pure pursuit does not cut the last corner when its look-ahead runs off
    the end).
    """
    curve = intersection_curve(action, tile_m, lane_offset_m)
    local: list[Point] = []
    if lead_in_m > 0:
        local.append((-lead_in_m, 0.0))
    local += curve.sample(60)
    end_heading_local = curve.heading(1.0)
    if run_out_m > 0:
        ex, ey = local[-1]
        local.append((ex + run_out_m * math.cos(end_heading_local), ey + run_out_m * math.sin(end_heading_local)))
    points = [entry.to_world(x, y) for x, y in _resample(local, spacing_m)]
    return Path(points, entry.theta + end_heading_local, action)


class PurePursuit:
    """Tracks a Path: steer toward the point ``lookahead_m`` ahead of the closest one.

    Progress only moves forward (the closest point is searched ahead of the
    last one), so a path that crosses near itself cannot make it jump back.
    Done when the closest point is within ``finish_m`` of the path's end
    (not counting the run-out).
    """

    def __init__(self, path: Path, lookahead_m: float, finish_m: float, run_out_m: float = 0.0):
        self.path, self.lookahead_m, self.finish_m = path, lookahead_m, finish_m
        self._index = 0
        # Where the curve ends and the run-out starts, as a cumulative length.
        pts = path.points
        self._cum = [0.0]
        for a, b in zip(pts, pts[1:]):
            self._cum.append(self._cum[-1] + math.dist(a, b))
        self._end_s = self._cum[-1] - run_out_m

    @property
    def progress_m(self) -> float:
        return self._cum[self._index]

    @property
    def done(self) -> bool:
        return self.progress_m >= self._end_s - self.finish_m

    def _advance_closest(self, pose: Pose) -> None:
        pts = self.path.points
        best, best_d = self._index, math.dist((pose.x, pose.y), pts[self._index])
        window_end = min(len(pts), self._index + 80)
        for i in range(self._index + 1, window_end):
            d = math.dist((pose.x, pose.y), pts[i])
            if d < best_d:
                best, best_d = i, d
        self._index = best

    def curvature(self, pose: Pose) -> float:
        """Signed curvature to command (+ left): 2*y / L^2 to the look-ahead point."""
        self._advance_closest(pose)
        target_s = self.progress_m + self.lookahead_m
        j = self._index
        while j < len(self.path.points) - 1 and self._cum[j] < target_s:
            j += 1
        tx, ty = self.path.points[j]
        lx, ly = pose.to_local(tx, ty)
        dist2 = lx * lx + ly * ly
        if dist2 < 1e-8:
            return 0.0
        return 2.0 * ly / dist2

    def cross_track(self, pose: Pose) -> float:
        """Distance from the pose to the closest path point (for tests and logs)."""
        return min(math.dist((pose.x, pose.y), p) for p in self.path.points)
