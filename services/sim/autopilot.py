"""The follower driving itself from ground truth: pure pursuit along the
route, keeping a gap to the leader, with optional smooth random wander.

For recording datasets with ground truth (lane, ArUco, DOLO): the follower
sees the road and the leader from the poses a real follower would have,
slightly off-centre and off-heading when ``noise`` > 0.
"""

from __future__ import annotations

import math

import msgspec
import numpy as np

from services.sim.route import Path
from shared.geometry import wrap_angle


class AutopilotConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """How the autopilot drives; the sim's ``autopilot`` parameters convert into it (an unknown key is an error)."""

    lookahead_m: float = 0.25
    max_speed_mps: float = 0.35
    gap_m: float = 0.5  # along the lane, follower camera to leader rear
    gap_gain: float = 1.5  # 1/s: speed per metre of gap error
    noise: float = 0.0  # 0: none; 1: ~4 cm lateral, ~0.1 rad/s yaw wander
    lateral_sigma_m: float = 0.04
    lateral_max_m: float = 0.07  # per unit noise: the wheels stay on the road
    yaw_sigma_radps: float = 0.1
    wander_tau_s: float = 1.5  # how slowly the wander changes


class Autopilot:
    def __init__(self, path: Path, config: AutopilotConfig, rng: np.random.Generator):
        self.path, self.config, self.rng = path, config, rng
        self.index = 0
        self.s = 0.0
        self._lateral = 0.0
        self._yaw = 0.0

    def _wander(self, dt: float) -> None:
        """Ornstein-Uhlenbeck: zero-mean, stationary sigma, correlated over tau."""
        cfg = self.config
        if cfg.noise <= 0:
            return
        a = math.exp(-dt / cfg.wander_tau_s)
        b = math.sqrt(1 - a * a)
        self._lateral = a * self._lateral + b * cfg.noise * cfg.lateral_sigma_m * float(self.rng.standard_normal())
        limit = cfg.noise * cfg.lateral_max_m
        self._lateral = min(max(self._lateral, -limit), limit)
        self._yaw = a * self._yaw + b * cfg.noise * cfg.yaw_sigma_radps * float(self.rng.standard_normal())

    def command(self, xy: np.ndarray, heading: float, leader_s: float, dt: float,
                camera_forward_m: float, leader_rear_m: float) -> tuple[float, float]:
        """(v, omega) for a follower at (xy, heading)."""
        cfg = self.config
        self._wander(dt)
        self.index, self.s, _, _ = self.path.locate(xy, self.index)
        gap = (leader_s - leader_rear_m) - (self.s + camera_forward_m)
        v = float(np.clip(cfg.gap_gain * (gap - cfg.gap_m), 0.0, cfg.max_speed_mps))
        end_room = self.path.length - self.s - 0.1
        v = min(v, max(0.0, 1.5 * end_room))
        goal = self.path.at(min(self.s + cfg.lookahead_m, self.path.length))
        left = np.array([-math.sin(goal.heading), math.cos(goal.heading)])
        target = goal.point + self._lateral * left
        d = target - xy
        alpha = wrap_angle(math.atan2(d[1], d[0]) - heading)
        dist = max(float(np.hypot(*d)), 1e-3)
        curvature = 2.0 * math.sin(alpha) / dist
        omega = v * curvature + (self._yaw if v > 0.02 else 0.0)
        return v, float(np.clip(omega, -7.0, 7.0))
