"""The scripted leader: drives a Path at a set speed, with optional pauses at
stop lines, random stops and speed changes, so a follower must brake and go.

Pure: it moves an arc length along the path; the world puts the robot there.
"""

from __future__ import annotations

from dataclasses import dataclass

import msgspec
import numpy as np

from services.sim.route import Path, Place


class LeaderConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The leader's driving and looks; the sim's ``leader`` parameters convert into it (an unknown key is an error)."""

    speed_mps: float = 0.2
    accel_mps2: float = 0.5  # both ways: a leader that stops does so in ~0.4 s
    stop_line_pause_s: float = 0.0  # wait at each stop line before entering the intersection
    stop_every_s: float = 0.0  # mean time between random stops (0: never)
    stop_duration_s: float = 2.0
    speed_change_every_s: float = 0.0  # mean time between random speed changes (0: never)
    speed_jitter: float = 0.4  # a change picks speed_mps * U(1 - jitter, 1 + jitter)
    rear_m: float = 0.1005  # body centre to rear face
    front_m: float = 0.1005  # body centre to nose
    color: str = "blue"  # the duckiebot mesh's colour (gym-duckietown's textures: blue, red, ...)

    def __post_init__(self):
        if not 0.0 < self.speed_mps <= 0.6:
            raise ValueError(f"leader speed {self.speed_mps} m/s: must be in (0, 0.6], the duckiebot's top speed")
        if self.accel_mps2 <= 0:
            raise ValueError("leader accel must be positive")


@dataclass
class LeaderEvent:
    kind: str  # enter | leave
    tile: tuple[int, int]
    turn: str


class ScriptedLeader:
    def __init__(self, path: Path, s0: float, config: LeaderConfig, rng: np.random.Generator):
        self.path, self.config, self.rng = path, config, rng
        self.s = float(s0)
        self.v = 0.0
        self.t = 0.0
        self.intersections_done = 0
        self._entries = [s for s, _ in path.entries()]
        self._paused_at: set[int] = set()
        self._pause_until = -1.0
        self._target = config.speed_mps
        self._next_stop = self._draw(config.stop_every_s)
        self._next_change = self._draw(config.speed_change_every_s)
        self._index = path.index_at(self.s)
        self.stopping_s = path.length - config.front_m  # the nose stops at the path's end

    def _draw(self, mean: float) -> float:
        return self.t + float(self.rng.exponential(mean)) if mean > 0 else float("inf")

    @property
    def done(self) -> bool:
        """The route is driven: every turn taken and the leader at rest at the end."""
        return self.s >= self.stopping_s - 1e-3 and self.v < 1e-3

    def place(self) -> Place:
        return self.path.at(self.s)

    def _speed_target(self) -> float:
        cfg = self.config
        if self.t >= self._next_change:
            self._target = cfg.speed_mps * float(self.rng.uniform(1 - cfg.speed_jitter, 1 + cfg.speed_jitter))
            self._target = min(max(self._target, 0.05), 0.6)
            self._next_change = self._draw(cfg.speed_change_every_s)
        if self.t >= self._next_stop:
            self._pause_until = self.t + cfg.stop_duration_s
            self._next_stop = self._pause_until + self._draw(cfg.stop_every_s) - self.t
        if self.t < self._pause_until:
            return 0.0
        return self._target

    def _limit_s(self) -> float:
        """Where the leader must be stopped by: a stop line it has to wait at, or the end."""
        cfg = self.config
        limit = self.stopping_s
        if cfg.stop_line_pause_s > 0:
            for k, entry in enumerate(self._entries):
                nose = self.s + cfg.front_m
                if k not in self._paused_at and nose <= entry + 1e-6:
                    limit = min(limit, entry - cfg.front_m)
                    break
        return limit

    def step(self, dt: float) -> list[LeaderEvent]:
        cfg = self.config
        target = self._speed_target()
        limit = self._limit_s()
        # Brake so as to stop at the limit: v^2 = 2 a d.
        room = max(limit - self.s, 0.0)
        target = min(target, float(np.sqrt(2 * cfg.accel_mps2 * room)))
        dv = np.clip(target - self.v, -cfg.accel_mps2 * dt, cfg.accel_mps2 * dt)
        self.v = max(0.0, self.v + float(dv))
        self.s = min(self.s + self.v * dt, limit)
        if self.s >= limit - 1e-4 and limit < self.stopping_s:
            self.v = 0.0
            k = next(k for k, e in enumerate(self._entries) if k not in self._paused_at)
            self._paused_at.add(k)
            self._pause_until = self.t + cfg.stop_line_pause_s
        self.t += dt
        return self._crossings()

    def _crossings(self) -> list[LeaderEvent]:
        events = []
        index = self.path.index_at(self.s)
        while self._index < index:
            before, after = self.path.segments[self._index], self.path.segments[self._index + 1]
            if after.in_intersection and not before.in_intersection:
                events.append(LeaderEvent("enter", after.tile, after.turn))
            if before.in_intersection and not after.in_intersection:
                events.append(LeaderEvent("leave", before.tile, before.turn))
                self.intersections_done += 1
            self._index += 1
        return events
