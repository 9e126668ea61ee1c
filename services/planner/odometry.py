"""Dead reckoning of the follower's pose from its own commands (there is no pose input).

The pose lives in an arbitrary "odometry" frame that starts at the origin; only
short stretches of it are used (an approach, one intersection), where the drift
of integrating commands stays small.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def wrap(angle: float) -> float:
    """An angle wrapped to (-pi, pi]."""
    a = math.fmod(angle + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


@dataclass
class Pose:
    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0

    def to_local(self, px: float, py: float) -> tuple[float, float]:
        """A point of the odometry frame in this pose's frame (x ahead, y left)."""
        dx, dy = px - self.x, py - self.y
        c, s = math.cos(self.theta), math.sin(self.theta)
        return c * dx + s * dy, -s * dx + c * dy

    def to_world(self, lx: float, ly: float) -> tuple[float, float]:
        """A point of this pose's frame in the odometry frame."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return self.x + c * lx - s * ly, self.y + s * lx + c * ly


class Odometry:
    """Integrates (v, omega) exactly along an arc, so large steps stay on the circle."""

    def __init__(self):
        self.pose = Pose()
        self.distance = 0.0  # path length travelled, for "how far since" questions

    def advance(self, v: float, omega: float, dt: float) -> Pose:
        if dt <= 0.0:
            return self.pose
        p = self.pose
        dtheta = omega * dt
        if abs(dtheta) < 1e-6:
            p.x += v * dt * math.cos(p.theta + 0.5 * dtheta)
            p.y += v * dt * math.sin(p.theta + 0.5 * dtheta)
        else:
            r = v / omega
            p.x += r * (math.sin(p.theta + dtheta) - math.sin(p.theta))
            p.y -= r * (math.cos(p.theta + dtheta) - math.cos(p.theta))
        p.theta = wrap(p.theta + dtheta)
        self.distance += abs(v) * dt
        return p
