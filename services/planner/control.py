"""Feedback laws: a PID for lane following and a gap controller for the leader.

Lane following steers on the lateral offset of a point a little ahead of the
robot, y = d + L*sin(phi) (d lateral offset, phi heading, both + to the left of
the right-lane centre). Steering on that point instead of on d and phi
separately keeps the loop stable at any forward speed, even when stopped: with
omega = -k*y the look-ahead point converges in time 1/(k*L) and d follows it.
The integral term supplies the steady yaw rate a curve needs; where the lane
estimate knows the bend's curvature k (the lane fit from the map's bends), a
feed-forward v*k supplies it at once, and the PID only corrects: the straight
look-ahead error is measured from the lane's tangent at the foot point, so on
the bend's centre line it is zero, and with the feed-forward so is the
command's error.

With the robot's response in the loop (0.15 s dead time, then a 0.25 s lag on
the yaw rate) the loop's damping falls as speed rises: with d' = v*phi the
offset obeys d'' = -k*v*d - k*L*d' (plus the lag), and at the gains tuned for
0.2 m/s it was barely damped there and unstable from about 0.22 m/s (a robot
starting 19 deg off weaved to -41 and +52 deg at 0.25 m/s; catching up at
0.45 m/s out of a bend it crossed the lane's lines). Above ``schedule_mps`` the
gains fall as 1/v and the look-ahead grows as v, which keeps k*v and k*L, so
the loop in metres of offset behaves at every speed as it does at
``schedule_mps`` (tests/test_planner_units.py, with the robot's response).
"""

from __future__ import annotations

import math
from typing import Optional


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class PID:
    """PID with derivative on the measurement and clamped, conditional integration.

    - Derivative on the measurement (not the error): a set-point change gives
      no kick, and it is low-pass filtered (time constant ``d_tau_s``) because
      lane estimates are noisy frame to frame.
    - Anti-windup: the integral is clamped to +/- ``i_limit`` of output, and it
      does not grow while the output is saturated in the direction it would
      push (conditional integration).
    """

    def __init__(self, kp: float, ki: float, kd: float, out_limit: float, i_limit: float, d_tau_s: float = 0.05):
        self.kp, self.ki, self.kd = kp, ki, kd
        self.out_limit, self.i_limit, self.d_tau_s = out_limit, i_limit, d_tau_s
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0  # in output units
        self._last_meas: Optional[float] = None
        self._deriv = 0.0
        self.output = 0.0

    def update(self, setpoint: float, measurement: float, dt: float, freeze_integral: bool = False,
               gain_divisor: float = 1.0) -> float:
        """``gain_divisor``: kp and ki divided by this for this update (gain scheduling; the PID's own stay)."""
        kp, ki = self.kp / gain_divisor, self.ki / gain_divisor
        error = setpoint - measurement
        if self._last_meas is not None and dt > 0:
            raw = -(measurement - self._last_meas) / dt
            alpha = dt / (self.d_tau_s + dt)
            self._deriv += alpha * (raw - self._deriv)
        self._last_meas = measurement
        unsat = kp * error + self.integral + self.kd * self._deriv
        if not freeze_integral and dt > 0 and ki != 0.0:
            step = ki * error * dt
            pushing_out = (unsat >= self.out_limit and step > 0) or (unsat <= -self.out_limit and step < 0)
            if not pushing_out:
                self.integral = clamp(self.integral + step, -self.i_limit, self.i_limit)
        self.output = clamp(kp * error + self.integral + self.kd * self._deriv, -self.out_limit, self.out_limit)
        return self.output


class LaneController:
    """Yaw rate from a lane estimate: PID on the look-ahead lateral error, gain-scheduled on speed above
    ``schedule_mps`` (the module docstring; 0: the gains and look-ahead at every speed as given)."""

    def __init__(self, kp: float, ki: float, kd: float, lookahead_m: float, omega_max: float,
                 i_limit: float, d_tau_s: float, min_speed_mps: float, schedule_mps: float = 0.0,
                 curvature_feedforward: float = 0.0, curvature_lead_s: float = 0.0):
        self.lookahead_m = lookahead_m
        self.min_speed_mps = min_speed_mps
        self.schedule_mps = schedule_mps
        self.curvature_feedforward, self.curvature_lead_s = curvature_feedforward, curvature_lead_s
        self.pid = PID(kp, ki, kd, out_limit=omega_max, i_limit=i_limit, d_tau_s=d_tau_s)

    @classmethod
    def from_params(cls, lane) -> "LaneController":
        """From the planner's ``lane`` parameter group (services/planner/params.py Lane)."""
        return cls(lane.kp, lane.ki, lane.kd, lane.lookahead_m, lane.omega_max, lane.i_limit, lane.d_tau_s,
                   lane.min_speed_mps, lane.schedule_mps, lane.curvature_feedforward, lane.curvature_lead_s)

    def curvature_for(self, here_per_m: float, ahead_per_m: float, change_m: float, speed_mps: float) -> float:
        """The lane's curvature the feed-forward turns by: the one past a change ``change_m`` ahead once we
        are within ``curvature_lead_s`` of it (the robot's dead time and lag: turning in as the bend begins,
        not after), else the one at the foot point. ``change_m`` 0: one curvature."""
        return ahead_per_m if 0.0 < change_m <= speed_mps * self.curvature_lead_s else here_per_m

    def scale(self, speed_mps: float) -> float:
        """How much the look-ahead is stretched (and the gains divided) at this speed."""
        return max(1.0, speed_mps / self.schedule_mps) if self.schedule_mps > 0 else 1.0

    def error(self, lateral_offset_m: float, heading_rad: float, speed_mps: float = 0.0) -> float:
        return lateral_offset_m + self.lookahead_m * self.scale(speed_mps) * math.sin(heading_rad)

    def update(self, lateral_offset_m: float, heading_rad: float, speed_mps: float, dt: float,
               curvature_per_m: float = 0.0) -> float:
        """``curvature_per_m``: the lane's, for the feed-forward (``curvature_for``; 0: a straight road)."""
        y = self.error(lateral_offset_m, heading_rad, speed_mps)
        # Standing still, there is no curve to integrate against: hold the integral.
        omega = self.pid.update(0.0, y, dt, freeze_integral=speed_mps < self.min_speed_mps,
                                gain_divisor=self.scale(speed_mps))
        if speed_mps < self.min_speed_mps:
            return 0.0
        limit = self.pid.out_limit
        return clamp(omega + self.curvature_feedforward * speed_mps * curvature_per_m, -limit, limit)

    def reset(self) -> None:
        self.pid.reset()


class GapController:
    """Forward speed that holds the gap to the leader.

    v = v_leader + kp * (gap - target) with v_leader = own speed + closing rate
    (the gap's rate of change, from the leader filter). Inside the band the
    proportional term is halved so the follower does not hunt around the
    target; the result is capped to [0, v_max].
    """

    def __init__(self, target_m: float, band_m: float, kp: float, v_max: float, rate_gain: float = 1.0):
        self.target_m, self.band_m, self.kp, self.v_max, self.rate_gain = target_m, band_m, kp, v_max, rate_gain

    def in_band(self, gap_m: float) -> bool:
        return abs(gap_m - self.target_m) <= self.band_m

    def speed(self, gap_m: float, gap_rate_mps: float, own_speed_mps: float) -> float:
        error = gap_m - self.target_m
        kp = self.kp * (0.5 if abs(error) <= self.band_m else 1.0)
        v_leader = max(0.0, own_speed_mps + self.rate_gain * gap_rate_mps)
        return clamp(v_leader + kp * error, 0.0, self.v_max)


class RateLimiter:
    """Bounds how fast the commanded speed may rise and fall (m/s^2)."""

    def __init__(self, accel: float, decel: float):
        self.accel, self.decel = accel, decel
        self.value = 0.0

    def update(self, target: float, dt: float) -> float:
        if dt <= 0:
            return self.value
        self.value = clamp(target, self.value - self.decel * dt, self.value + self.accel * dt)
        return self.value

    def reset(self, value: float = 0.0) -> None:
        self.value = value
