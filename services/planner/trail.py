"""The leader's trail: where its marker has been, in the odometry frame, and pure pursuit along it.

The leader drives the right-lane centre, so the points it has passed are the best
lane model we have where the lane detector is weakest (curves: the sim draws the
outer white line as straight pieces, and a right bend is tighter than the camera's
near range). Each tracker fix (distance, bearing from the camera) is placed in the
odometry frame with our pose at that frame; steering towards the trail point one
look-ahead away is pure pursuit. The trail is only as good as dead reckoning over
the last metre or so, which is why odometry models the robot's lag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from shared.geometry import wrap_angle
from shared.odometry import Pose


@dataclass
class _Point:
    t: float
    x: float
    y: float
    heading: float = 0.0  # the leader's, odometry frame
    synthetic: bool = False  # extended through a bend, not seen


class LeaderTrail:
    def __init__(self, camera_forward_m: float, spacing_m: float = 0.01, max_age_s: float = 8.0,
                 max_points: int = 400, bridge_m: float = 0.20):
        self.camera_forward_m = camera_forward_m
        self.bridge_m = bridge_m
        self.spacing_m = spacing_m
        self.max_age_s = max_age_s
        self.max_points = max_points
        self.points: list[_Point] = []
        self.extended = False

    def reset(self) -> None:
        self.points.clear()
        self.extended = False

    def add(self, t: float, pose: Pose, distance_m: float, bearing_rad: float, yaw_rad: float = 0.0) -> None:
        """One fix of the leader's marker, seen from ``pose`` (the axle; the camera is ahead of it)."""
        lx = self.camera_forward_m + distance_m * math.cos(bearing_rad)
        ly = distance_m * math.sin(bearing_rad)
        x, y = pose.to_world(lx, ly)
        if self.points and self.points[-1].synthetic:
            self._seen_again(x, y)
        self.extended = False
        if self.points and math.hypot(x - self.points[-1].x, y - self.points[-1].y) < self.spacing_m:
            return
        self.points.append(_Point(t, x, y, wrap_angle(pose.theta + yaw_rad)))
        del self.points[:-self.max_points]

    def _seen_again(self, x: float, y: float) -> None:
        """The leader is seen again at (x, y) after the bend was completed for it. Where the guess passes
        within ``bridge_m`` of the new fix it was right: the guessed road up to there stays, the part
        beyond goes. Dropping it all left the trail with nothing between our last fixes, short of the
        bend, and the new one beyond it, and pure pursuit cut straight across: on loop_obstacles the
        follower left the bend 7 cm wide and hit a cone. Else the guess was wrong and all of it goes."""
        guessed = [i for i, p in enumerate(self.points) if p.synthetic]
        nearest = min(guessed, key=lambda i: math.hypot(self.points[i].x - x, self.points[i].y - y))
        near = self.points[nearest]
        if math.hypot(near.x - x, near.y - y) <= self.bridge_m:
            del self.points[nearest:]
        else:
            self.points = [p for p in self.points if not p.synthetic]

    def extend_through_bend(self, t: float, radius: dict, min_turn_rad: float, run_out_m: float,
                            own_heading: Optional[float] = None) -> bool:
        """The leader vanished: if it was part-way round a bend, finish the bend for it.

        Duckietown bends turn a quarter circle with a radius known per side, and the
        marker turns away from us (or leaves the view) half-way round a tight one,
        just when we need the trail most. Measured from the direction of the oldest
        trail point still ahead of us (the road before the bend), or from our own
        heading ``own_heading`` (None: not known to be the road's) where that turned
        at least twice ``min_turn_rad`` and more than the trail the same way (the trail
        began inside the bend: the leader was first seen there), a heading change of
        ``min_turn_rad`` or more is completed to 90 degrees along that side's radius,
        then ``run_out_m`` straight. Once per disappearance; a new fix discards it.
        """
        if self.extended or len(self.points) < 2:
            return False
        self.extended = True
        first, last = self.points[0], self.points[-1]
        turned = wrap_angle(last.heading - first.heading)
        if own_heading is not None:
            # At an episode's start the follower stood behind a leader already in a sharp bend: its trail
            # began 70 deg into it, "turned" read 18 deg, nothing was completed, and the trail ended a
            # third of the way round; the follower drove on out of the bend (ETH_small_intersect seed 12).
            from_us = wrap_angle(last.heading - own_heading)
            if from_us * turned >= 0.0 and abs(from_us) > max(abs(turned), 2.0 * min_turn_rad):
                turned = from_us
        if abs(turned) < min_turn_rad:
            return False
        side = 1.0 if turned > 0 else -1.0
        r = radius["LEFT" if side > 0 else "RIGHT"]
        remaining = max(0.0, math.pi / 2 - abs(turned))
        # Centre of the bend, to the side of the leader's last pose.
        cx = last.x - side * r * math.sin(last.heading)
        cy = last.y + side * r * math.cos(last.heading)
        h = last.heading
        steps = max(1, int(remaining * r / self.spacing_m))
        for i in range(1, steps + 1):
            a = h + side * remaining * i / steps
            self.points.append(_Point(t, cx + side * r * math.sin(a), cy - side * r * math.cos(a), a, True))
        end = self.points[-1]
        for i in range(1, int(run_out_m / self.spacing_m) + 1):
            d = i * self.spacing_m
            self.points.append(_Point(t, end.x + d * math.cos(end.heading), end.y + d * math.sin(end.heading),
                                      end.heading, True))
        return True

    def prune(self, t: float, pose: Pose) -> None:
        """Drop what is behind us (already driven over) and what is too old to trust."""
        keep_from = 0
        for i, p in enumerate(self.points):
            lx, _ = pose.to_local(p.x, p.y)
            if lx > 0.0 and (t - p.t <= self.max_age_s or p.synthetic):
                keep_from = i
                break
        else:
            keep_from = len(self.points)
        del self.points[:keep_from]

    def gap_along(self, pose: Pose, step_m: float = 0.05, max_ratio: float = 1.5) -> Optional[tuple[float, float]]:
        """(camera to the leader's last fix along the trail it drove, that fix's time): the gap along the
        lane when it was last seen (GapSpec's straight line is shorter in a bend).

        Walked in ``step_m`` pieces, so the measurement's frame-to-frame scatter does not add length; the
        bend extension's guesses beyond the last fix are not walked. None when no fix is ahead of the
        camera, or when the walk is more than ``max_ratio`` times the straight line (then it is not the
        road between us: a trail left from before a turn we did not follow)."""
        fixes = [i for i, p in enumerate(self.points) if not p.synthetic]
        if not fixes:
            return None
        ahead = [p for p in self.points[:fixes[-1] + 1] if pose.to_local(p.x, p.y)[0] > self.camera_forward_m]
        if not ahead:
            return None
        cx, cy = pose.to_world(self.camera_forward_m, 0.0)
        last = ahead[-1]
        length, x, y = 0.0, cx, cy
        for p in ahead:
            piece = math.hypot(p.x - x, p.y - y)
            if piece >= step_m or p is last:
                length += piece
                x, y = p.x, p.y
        straight = math.hypot(last.x - cx, last.y - cy)
        return (length, last.t) if length <= max_ratio * max(straight, 1e-6) else None

    def leader_speed(self, at: float, window_s: float = 0.5, min_span_s: float = 0.2) -> Optional[float]:
        """The leader's speed over the ground at time ``at`` (when it was last measured) from its trail: the
        straight line from its fix ``window_s`` before to its last fix, over the time between. A leader
        standing still in view adds no trail points, so its speed falls to zero as ``at`` moves on. None
        without a fix old enough to span ``min_span_s``."""
        fixes = [p for p in self.points if not p.synthetic and p.t <= at]
        if not fixes:
            return None
        old = fixes[0]
        for p in fixes:
            if p.t > at - window_s:
                break
            old = p
        span = at - old.t
        if span < min_span_s:
            return None
        last = fixes[-1]
        return math.hypot(last.x - old.x, last.y - old.y) / span

    def reach_m(self, pose: Pose) -> float:
        """How far ahead of us the trail goes (0 when there is none)."""
        if not self.points:
            return 0.0
        p = self.points[-1]
        return math.hypot(p.x - pose.x, p.y - pose.y)

    def target(self, pose: Pose, lookahead_m: float) -> Optional[tuple[float, float]]:
        """The first trail point at least ``lookahead_m`` away, in our frame; None if the trail is shorter."""
        for p in self.points:
            lx, ly = pose.to_local(p.x, p.y)
            if lx > 0.0 and math.hypot(lx, ly) >= lookahead_m:
                return lx, ly
        return None

    def curvature(self, pose: Pose, lookahead_m: float) -> Optional[float]:
        """Pure pursuit: the arc through the target point, tangent to our heading (+ left)."""
        tgt = self.target(pose, lookahead_m)
        if tgt is None:
            return None
        lx, ly = tgt
        return 2.0 * ly / (lx * lx + ly * ly)
