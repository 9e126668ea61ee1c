"""Our own motion between two frames, dead-reckoned from the planner's commands.

The tracker's association (services/tracker/association.py) and the lane's marking memory
(services/lane/memory.py) both need how we moved between frames. The association predicts where
the leader will be in the camera's frame. Without knowing how we moved, a prediction made before a
bend is wrong by our own turning: 4 rad/s for 0.3 s swings a robot 0.5 m ahead by 0.6 m sideways,
so the gate had to grow at 0.8 m/s while the leader was unseen, wide enough to take another robot
in the oncoming lane for it (loop_dyn_duckiebots). The commands that moved us are on the bus
(planner.cmd), and the planner dead-reckons them already: the same odometry (shared/odometry.py)
and the same robot response (shared/contract.py FOLLOWER_RESPONSE) give the camera's motion from
one frame to the next. With ``camera_forward_m`` 0 it is the axle's motion.

Each frame the odometry advances, by the time since the last frame, with the latest command heard
(the one the robot is acting on; a command in flight acts after the response's dead time). No
motion is given (None) before the first command, after time went backwards (a new episode), after
a step longer than ``max_step_s`` (a stall: what happened in it is unknown) or when the latest
command is older than ``stale_s`` of wall time (the planner has gone): the association then falls
back to its wider gate.

Pure: no bus, no image. The node feeds it commands and frame stamps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from shared.contract import FOLLOWER_RESPONSE, RobotResponse
from shared.geometry import wrap_angle
from shared.odometry import Actuator, Odometry, Pose


@dataclass(frozen=True)
class CameraMotion:
    """Where the camera is now, in the camera's ground frame at the last frame (x ahead, y left),
    how far it turned (left positive), and over how long (seconds)."""

    x: float
    y: float
    theta: float
    dt: float = 0.0

    def point(self, xy: np.ndarray) -> np.ndarray:
        """Points fixed on the ground (one (2,) or (N, 2)), from the last frame's camera coordinates into
        this frame's."""
        xy = np.asarray(xy, dtype=float)
        c, s = math.cos(self.theta), math.sin(self.theta)
        dx, dy = xy[..., 0] - self.x, xy[..., 1] - self.y
        return np.stack((c * dx + s * dy, -s * dx + c * dy), axis=-1)

    def vector(self, v: np.ndarray) -> np.ndarray:
        """A direction (a velocity over the ground), from the last frame's axes into this frame's."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array([c * float(v[0]) + s * float(v[1]), -s * float(v[0]) + c * float(v[1])])


def camera_motion(before: Pose, after: Pose, camera_forward_m: float, dt: float = 0.0) -> CameraMotion:
    """The camera's motion between two poses of the axle (any frame, x, y, theta), ``dt`` apart, in the
    earlier camera frame: the axle's displacement turned into the earlier axle frame, then the camera's,
    which sits ``camera_forward_m`` ahead of the axle and swings sideways as the robot turns."""
    c, s = math.cos(before.theta), math.sin(before.theta)
    dx, dy = after.x - before.x, after.y - before.y
    ax, ay = c * dx + s * dy, -s * dx + c * dy
    dtheta = wrap_angle(after.theta - before.theta)
    f = camera_forward_m
    return CameraMotion(ax + f * (math.cos(dtheta) - 1.0), ay + f * math.sin(dtheta), dtheta, dt)


@dataclass(frozen=True)
class EgoMotionParams:
    camera_forward_m: float = 0.066  # camera ahead of the axle (CameraInfo's camera_forward_m)
    max_step_s: float = 0.5  # a longer gap between frames: the motion in it is unknown
    stale_s: float = 0.5  # wall seconds: an older command means the planner is not driving us any more


class EgoMotion:
    def __init__(self, params: EgoMotionParams = EgoMotionParams(), response: RobotResponse = FOLLOWER_RESPONSE):
        self.params = params
        self._response = response
        self.reset()

    def reset(self) -> None:
        self._odometry = Odometry(Actuator(self._response.delay_s, self._response.tau_v_s, self._response.tau_w_s))
        self._command: Optional[tuple[float, float]] = None
        self._command_wall: float = -math.inf
        self._stamp: Optional[float] = None

    def set_camera_forward(self, metres: float) -> None:
        self.params = replace(self.params, camera_forward_m=float(metres))

    def on_command(self, linear_mps: float, angular_radps: float, wall_time: float) -> None:
        if math.isfinite(linear_mps) and math.isfinite(angular_radps):
            self._command = (float(linear_mps), float(angular_radps))
            self._command_wall = float(wall_time)

    def step(self, stamp: float, wall_time: float) -> Optional[CameraMotion]:
        """The camera's motion since the last frame (``stamp`` in sim seconds); None when it is unknown."""
        if self._stamp is not None and stamp < self._stamp:
            self.reset()  # time went backwards: a new episode
        last, self._stamp = self._stamp, float(stamp)
        if last is None:
            return None
        dt = stamp - last
        if self._command is None or dt > self.params.max_step_s or wall_time - self._command_wall > self.params.stale_s:
            self._odometry.actuator.reset()  # what it was doing is unknown: start the next stretch from rest
            return None
        pose = self._odometry.pose
        before = Pose(pose.x, pose.y, pose.theta)  # advance() moves the odometry's pose in place
        after = self._odometry.advance(self._command[0], self._command[1], dt)
        return camera_motion(before, after, self.params.camera_forward_m, dt)
