"""A scripted kinematic world for planner tests and recordings (a test double, not the sim).

A road is a right-lane-centre polyline built from pieces (straight, curve,
intersection with an action); the leader drives exactly on it at a scripted
speed, the follower is a unicycle driven by the planner's commands. Each frame
the world produces what the lane and tracker services would publish: a
LaneEstimate (lateral offset and heading against the polyline, the distance
from the camera to the next stop line when in view, "no estimate" inside
intersections) and a Target (distance, bearing, yaw of the leader's rear
marker, found only when it faces the camera within the field of view).
Geometry follows Duckietown: 0.585 m tiles, lanes 0.117 m off the centre line.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Optional

from services.planner.turns import LEFT, STRAIGHT
from shared import schema
from shared.geometry import wrap_angle
from shared.odometry import Actuator, Odometry, Pose

TILE = 0.585
LANE_OFFSET = 0.117
CAMERA_FORWARD = 0.066  # camera ahead of the axle: gym-duckietown's, which the sim's CameraInfo carries
ROBOT_RESPONSE = (0.15, 0.20, 0.25)  # dead time, speed and yaw-rate lags (s): gym-duckietown DB18
MARKER_BEHIND = 0.09  # leader's rear marker behind its axle
FRAME_DT = 1.0 / 30.0


def camera_info(seq: int = 0, stamp: float = 0.0) -> schema.CameraInfo:
    """The CameraInfo a planner in this world gets. It reads only where the camera sits on the robot;
    the intrinsics are the sim's 640x480 camera, roughly, to make a valid message."""
    return schema.CameraInfo(seq=seq, stamp=stamp, width=640, height=480, K=[290.0, 0.0, 319.5, 0.0, 290.0, 239.5,
                             0.0, 0.0, 1.0], camera_height_m=0.108, camera_pitch_rad=math.radians(19.15),
                             camera_forward_m=CAMERA_FORWARD)


@dataclass
class Road:
    points: list[tuple[float, float]] = field(default_factory=list)
    headings: list[float] = field(default_factory=list)
    s: list[float] = field(default_factory=list)
    stop_lines: list[float] = field(default_factory=list)  # arc lengths of stop lines
    intersections: list[tuple[float, float, str]] = field(default_factory=list)  # (s_in, s_out, action)

    def _add(self, x, y, h):
        if self.points:
            self.s.append(self.s[-1] + math.dist(self.points[-1], (x, y)))
        else:
            self.s.append(0.0)
        self.points.append((x, y))
        self.headings.append(h)

    def index_at(self, s: float) -> int:
        lo, hi = 0, len(self.s) - 1
        while lo < hi:
            mid = (lo + hi) // 2
            if self.s[mid] < s:
                lo = mid + 1
            else:
                hi = mid
        return lo

    def pose_at(self, s: float) -> Pose:
        i = self.index_at(min(max(s, 0.0), self.s[-1]))
        x, y = self.points[i]
        return Pose(x, y, self.headings[i])

    def in_intersection(self, s: float) -> bool:
        return any(a <= s <= b for a, b, _ in self.intersections)


def build_road(pieces: list[tuple], step: float = 0.005) -> Road:
    """Pieces: ("straight", metres), ("curve", "LEFT"|"RIGHT"), ("intersection", action)."""
    road = Road()
    x, y, h = 0.0, 0.0, 0.0
    road._add(x, y, h)
    for piece in pieces:
        kind, arg = piece
        if kind == "straight":
            n = max(1, int(arg / step))
            for _ in range(n):
                x += step * math.cos(h)
                y += step * math.sin(h)
                road._add(x, y, h)
            continue
        if kind == "intersection":
            road.stop_lines.append(road.s[-1])
        s_in = road.s[-1]
        if arg == STRAIGHT:
            length, radius, sign = TILE, None, 0
        else:
            sign = 1 if arg == LEFT else -1
            radius = TILE / 2 + LANE_OFFSET * sign
            length = radius * math.pi / 2
        n = max(1, int(length / step))
        for _ in range(n):
            if radius is None:
                x += step * math.cos(h)
                y += step * math.sin(h)
            else:
                dh = sign * step / radius
                x += step * math.cos(h + dh / 2)
                y += step * math.sin(h + dh / 2)
                h = wrap_angle(h + dh)
            road._add(x, y, h)
        if kind == "intersection":
            road.intersections.append((s_in, road.s[-1], arg))
    return road


@dataclass
class Frame:
    lane: schema.LaneEstimate
    targets: list[tuple[str, schema.Target]]


class World:
    """Leader on the road at a scripted speed, follower driven by commands."""

    def __init__(self, road: Road, gap_m: float = 0.45, leader_speed=0.2, seed: int = 0,
                 trackers: tuple[str, ...] = ("aruco",), noise: bool = True, fov_rad: float = math.radians(80),
                 stop_line_range: tuple[float, float] = (0.12, 0.8), leader_pauses=(),
                 facing_rad: float = math.radians(60)):
        """``leader_pauses``: (arc length, seconds): the leader stands that long where it reaches each.
        ``facing_rad``: the marker is seen turned at most this far from the camera's line of sight."""
        self.road = road
        self.rng = random.Random(seed)
        self.noise = noise
        self.leader_speed = leader_speed if callable(leader_speed) else (lambda t: leader_speed)
        self.leader_pauses = sorted(leader_pauses)
        self._paused_until = -1.0
        self.trackers = list(trackers)
        self.fov = fov_rad
        self.facing_rad = facing_rad
        self.stop_line_range = stop_line_range
        self.t = 0.0
        self.seq = 0
        self.s_leader = gap_m + CAMERA_FORWARD + MARKER_BEHIND
        # World pose of the follower (starts at s=0 on the lane centre). Its wheels respond like the
        # sim's DB18 model (dead time, then a lag), so the planner meets the same robot here as there.
        self.follower = Odometry(Actuator(*ROBOT_RESPONSE))
        self._f_index = 0
        self.collided = False
        self.follower_turns: list[str] = []
        self._in_int: Optional[int] = None
        self.gaps: list[float] = []

    # --- ground truth ---------------------------------------------------------

    def follower_s(self) -> tuple[float, float, float]:
        """(arc length, lateral offset + left, heading error + left) of the follower against the road."""
        p = self.follower.pose
        best, best_d = self._f_index, float("inf")
        for i in range(max(0, self._f_index - 20), min(len(self.road.points), self._f_index + 200)):
            d = math.dist((p.x, p.y), self.road.points[i])
            if d < best_d:
                best, best_d = i, d
        self._f_index = best
        rx, ry = self.road.points[best]
        h = self.road.headings[best]
        lateral = -(p.x - rx) * math.sin(h) + (p.y - ry) * math.cos(h)
        return self.road.s[best], lateral, wrap_angle(p.theta - h)

    def leader_pose(self) -> Pose:
        return self.road.pose_at(self.s_leader)

    def marker_in_follower(self) -> tuple[float, float, float]:
        """(distance, bearing, yaw) of the leader's rear marker from the follower's camera."""
        lp = self.leader_pose()
        mx, my = lp.x - MARKER_BEHIND * math.cos(lp.theta), lp.y - MARKER_BEHIND * math.sin(lp.theta)
        fp = self.follower.pose
        cam = Pose(*fp.to_world(CAMERA_FORWARD, 0.0), fp.theta)
        lx, ly = cam.to_local(mx, my)
        return math.hypot(lx, ly), math.atan2(ly, lx), wrap_angle(lp.theta - fp.theta)

    # --- one frame --------------------------------------------------------------

    def observe(self) -> Frame:
        s, lateral, heading = self.follower_s()
        n = self.rng.gauss if self.noise else (lambda mu, sigma: mu)
        in_int = self.road.in_intersection(s)
        stop_dist = None
        fp = self.follower.pose
        cam = Pose(*fp.to_world(CAMERA_FORWARD, 0.0), fp.theta)
        for sl in self.road.stop_lines:
            if sl < s:
                continue
            # Seen only when it is really in front of the camera (not around a curve): the
            # line's centre within the near and far range ahead and within the lane's width.
            lx, ly = cam.to_local(*self.road.pose_at(sl).to_world(0.0, 0.0)[:2])
            if self.stop_line_range[0] <= lx <= self.stop_line_range[1] and abs(ly) < 0.12:
                stop_dist = max(0.0, n(lx, 0.01))
            break
        valid = not in_int and abs(lateral) < 0.25
        lane = schema.LaneEstimate(
            seq=self.seq, stamp=self.t, valid=valid, status="ok" if valid else "no_lines",
            lateral_offset_m=n(lateral, 0.01) if valid else 0.0, heading_rad=n(heading, 0.02) if valid else 0.0,
            confidence=0.9 if valid else 0.0, stop_line_distance_m=stop_dist,
        )
        dist, bearing, yaw = self.marker_in_follower()
        self.gaps.append(dist)
        # The marker is seen when it is in the field of view and faces the camera (within 60 deg by default).
        facing = abs(wrap_angle(yaw - bearing)) < self.facing_rad
        visible = dist < 1.5 and abs(bearing) < self.fov / 2 and facing
        targets = []
        for name in self.trackers:
            if visible:
                t = schema.Target(seq=self.seq, stamp=self.t, tracker=name, found=True,
                                  distance_m=max(0.0, n(dist, 0.01)), bearing_rad=n(bearing, 0.01),
                                  yaw_rad=n(yaw, 0.05), confidence=0.9)
            else:
                t = schema.Target(seq=self.seq, stamp=self.t, tracker=name, found=False)
            targets.append((name, t))
        return Frame(lane, targets)

    def apply(self, cmd: schema.Command, dt: float = FRAME_DT) -> None:
        """Drive both robots one frame: the follower by ``cmd``, the leader along the road."""
        self.follower.advance(cmd.linear_mps, cmd.angular_radps, dt)
        if self.t >= self._paused_until:
            self.s_leader += self.leader_speed(self.t) * dt
            if self.leader_pauses and self.s_leader >= self.leader_pauses[0][0]:
                self.s_leader = self.leader_pauses[0][0]
                self._paused_until = self.t + self.leader_pauses.pop(0)[1]
        self.t += dt
        self.seq += 1
        lp, fp = self.leader_pose(), self.follower.pose
        if math.dist((lp.x, lp.y), (fp.x, fp.y)) < 0.17:
            self.collided = True
        s, _, _ = self.follower_s()
        for k, (a, b, action) in enumerate(self.road.intersections):
            if a + 0.1 <= s <= b and self._in_int != k:
                self._in_int = k
        if self._in_int is not None:
            a, b, action = self.road.intersections[self._in_int]
            if s > b - 0.02 and len(self.follower_turns) <= self._in_int:
                self.follower_turns.append(action)
