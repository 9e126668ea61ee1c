"""Dead reckoning of the follower's pose from its own commands (there is no pose input).

The pose lives in an arbitrary "odometry" frame that starts at the origin; only
short stretches of it are used (an approach, one intersection), where the drift
of integrating commands stays small.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

from shared.geometry import wrap_angle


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


class Actuator:
    """What the robot does with a command: a dead time, then a first-order lag.

    A real Duckiebot (and gym-duckietown's DB18 model) does not move at the
    commanded speed at once: measured in the sim, a step in v shows after about
    0.15 s and settles with a 0.2 s time constant (omega: 0.25 s). Dead
    reckoning the raw commands over-counts distance by tens of centimetres on
    every start, which wrecks the stop-line countdown. Zero delay and zero
    time constants give back plain command integration.
    """

    def __init__(self, delay_s: float = 0.0, tau_v_s: float = 0.0, tau_w_s: float = 0.0):
        self.delay_s, self.tau_v_s, self.tau_w_s = delay_s, tau_v_s, tau_w_s
        self.reset()

    def reset(self) -> None:
        self.v = 0.0
        self.omega = 0.0
        self._pending: list[tuple[float, float, float]] = []  # (age, v, omega) not yet acting
        self._acting = (0.0, 0.0)

    def step(self, v_cmd: float, omega_cmd: float, dt: float) -> tuple[float, float]:
        """Advance by dt with (v_cmd, omega_cmd) just sent; the (v, omega) the robot had, on average."""
        self._pending.append((0.0, v_cmd, omega_cmd))
        self._pending = [(age + dt, v, w) for age, v, w in self._pending]
        while self._pending and self._pending[0][0] >= self.delay_s:
            self._acting = self._pending.pop(0)[1:]
        v0, w0 = self.v, self.omega
        self.v = _lag(self.v, self._acting[0], self.tau_v_s, dt)
        self.omega = _lag(self.omega, self._acting[1], self.tau_w_s, dt)
        # The mean over the step (trapezoid); with no lag the command holds for the whole step.
        v = 0.5 * (v0 + self.v) if self.tau_v_s > 0 else self.v
        w = 0.5 * (w0 + self.omega) if self.tau_w_s > 0 else self.omega
        return v, w


def _lag(x: float, target: float, tau: float, dt: float) -> float:
    if tau <= 0.0:
        return target
    return target + (x - target) * math.exp(-dt / tau)


class Odometry:
    """Integrates (v, omega) exactly along an arc, so large steps stay on the circle.

    With an ``Actuator`` the commands pass through the robot's response first."""

    def __init__(self, actuator: "Actuator | None" = None):
        self.pose = Pose()
        self.distance = 0.0  # path length travelled, for "how far since" questions
        self.actuator = actuator or Actuator()

    @property
    def speed(self) -> float:
        """The modelled forward speed now (what the robot does, not what it was told)."""
        return self.actuator.v

    def predict(self, horizon_s: float, step_s: float = 1.0 / 30.0) -> Pose:
        """Where the robot will be after ``horizon_s`` if it is told nothing new (commands in flight act)."""
        act = copy.deepcopy(self.actuator)
        p = Pose(self.pose.x, self.pose.y, self.pose.theta)
        last = act._pending[-1][1:] if act._pending else act._acting
        t = 0.0
        while t < horizon_s - 1e-9:
            dt = min(step_s, horizon_s - t)
            v, w = act.step(last[0], last[1], dt)
            _integrate(p, v, w, dt)
            t += dt
        return p

    def advance(self, v: float, omega: float, dt: float) -> Pose:
        if dt <= 0.0:
            return self.pose
        v, omega = self.actuator.step(v, omega, dt)
        _integrate(self.pose, v, omega, dt)
        self.distance += abs(v) * dt
        return self.pose


def _integrate(p: Pose, v: float, omega: float, dt: float) -> None:
    """Move ``p`` along the arc of (v, omega) for dt, exactly."""
    dtheta = omega * dt
    if abs(dtheta) < 1e-6:
        p.x += v * dt * math.cos(p.theta + 0.5 * dtheta)
        p.y += v * dt * math.sin(p.theta + 0.5 * dtheta)
    else:
        r = v / omega
        p.x += r * (math.sin(p.theta + dtheta) - math.sin(p.theta))
        p.y -= r * (math.cos(p.theta + dtheta) - math.cos(p.theta))
    p.theta = wrap_angle(p.theta + dtheta)
