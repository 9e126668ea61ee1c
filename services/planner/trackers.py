"""Which tracker to believe, and a filter over time of where the leader is.

Trackers are known by name only (from their keys); nothing here knows "aruco"
or "dolo". A tracker counts while it is *alive* (its liveliness token exists,
or it was never announced at all) and *fresh* (its last Target is no older
than ``stale_s``, in frame time). A Target with found=false is fresh: it says
"nothing seen", which is not "tracker gone".

Policies:
- ``prefer=A,B,...``: the first fresh tracker in the list is used; names not
  listed come after, alphabetically. If the one in use has not seen the leader
  for ``fallback_s`` while a later fresh one sees it, the later one is used
  (ArUco loses the marker in curves; DOLO still sees the robot).
- ``fuse``: every fresh tracker that sees the leader updates the filter, each
  weighted by the uncertainty it states in the Target (``*_sigma_*``: ArUco's grows
  with the square of the range, DOLO's linearly, both widen with low confidence;
  services/tracker/defaults.yaml), or by its configured noise when it states none.
  Measurements are applied in frame-time order as sequential Kalman updates, which
  for two measurements of one frame is their inverse-variance weighted mean.

Either way the measurements go through one constant-velocity Kalman filter per
quantity (distance, bearing, yaw), so switching trackers does not jump the
estimate, and the gap's rate of change comes out of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

from shared.geometry import wrap_angle


@dataclass(frozen=True)
class Policy:
    mode: str  # "prefer" | "fuse"
    order: tuple[str, ...] = ()

    @staticmethod
    def parse(text: str) -> "Policy":
        text = text.strip()
        if text == "fuse":
            return Policy("fuse")
        if text.startswith("prefer="):
            names = tuple(n.strip() for n in text[len("prefer="):].split(",") if n.strip())
            if not names:
                raise ValueError("prefer= needs at least one tracker name, e.g. prefer=aruco,dolo")
            return Policy("prefer", names)
        raise ValueError(f"unknown tracker policy {text!r}: use prefer=NAME[,NAME...] or fuse")

    def __str__(self) -> str:
        return "fuse" if self.mode == "fuse" else "prefer=" + ",".join(self.order)


class KF1D:
    """Constant-velocity Kalman filter of one scalar (optionally an angle)."""

    def __init__(self, accel_sigma: float, angular: bool = False):
        self.q = accel_sigma ** 2
        self.angular = angular
        self.x: Optional[list[float]] = None  # [value, rate]
        self.P = [[0.0, 0.0], [0.0, 0.0]]

    def predict(self, dt: float) -> None:
        if self.x is None or dt <= 0:
            return
        x, v = self.x
        self.x = [x + v * dt, v]
        if self.angular:
            self.x[0] = wrap_angle(self.x[0])
        p00, p01, p10, p11 = self.P[0][0], self.P[0][1], self.P[1][0], self.P[1][1]
        q = self.q
        dt2, dt3, dt4 = dt * dt, dt ** 3, dt ** 4
        self.P = [
            [p00 + dt * (p10 + p01) + dt2 * p11 + q * dt4 / 4, p01 + dt * p11 + q * dt3 / 2],
            [p10 + dt * p11 + q * dt3 / 2, p11 + q * dt2],
        ]

    def update(self, z: float, sigma: float) -> None:
        r = sigma * sigma
        if self.x is None:
            self.x = [z, 0.0]
            self.P = [[r, 0.0], [0.0, 0.25]]
            return
        innov = z - self.x[0]
        if self.angular:
            innov = wrap_angle(innov)
        s = self.P[0][0] + r
        k0, k1 = self.P[0][0] / s, self.P[1][0] / s
        self.x = [self.x[0] + k0 * innov, self.x[1] + k1 * innov]
        if self.angular:
            self.x[0] = wrap_angle(self.x[0])
        p00, p01, p10, p11 = self.P[0][0], self.P[0][1], self.P[1][0], self.P[1][1]
        self.P = [[(1 - k0) * p00, (1 - k0) * p01], [p10 - k1 * p00, p11 - k1 * p01]]

    def reset(self) -> None:
        self.x = None


@dataclass
class Leader:
    """The filtered leader in the follower's frame, as the planner uses it."""

    distance_m: float
    distance_rate_mps: float  # + opening
    bearing_rad: float
    yaw_rad: float
    seen_at: float  # frame time of the last measurement
    trackers: tuple[str, ...]  # who contributed to the last update


@dataclass
class Noise:
    distance_m: float = 0.03
    bearing_rad: float = 0.03
    yaw_rad: float = 0.15


@dataclass
class _TrackerRecord:
    last_stamp: Optional[float] = None
    last_found: Optional[float] = None  # stamp of the last found=true
    alive: bool = True  # False only after its liveliness token vanished
    announced: bool = False  # it has had a token at least once
    pending: list = field(default_factory=list)  # found targets not yet filtered


class TrackerPolicy:
    def __init__(self, policy: Policy, stale_s: float = 0.3, hold_s: float = 0.5, fallback_s: float = 0.2,
                 noise: Optional[dict[str, Noise]] = None, accel_sigma: float = 1.5, yaw_accel_sigma: float = 6.0,
                 min_confidence: float = 0.05):
        self.policy = policy
        self.stale_s, self.hold_s, self.fallback_s = stale_s, hold_s, fallback_s
        self.noise = noise or {}
        self.min_confidence = min_confidence
        self._records: dict[str, _TrackerRecord] = {}
        self._distance = KF1D(accel_sigma)
        self._bearing = KF1D(yaw_accel_sigma, angular=True)
        self._yaw = KF1D(yaw_accel_sigma, angular=True)
        self._filter_t: Optional[float] = None
        self._last_seen: Optional[float] = None
        self._last_contrib: tuple[str, ...] = ()
        self.in_use = ""

    # --- inputs ------------------------------------------------------------

    def observe(self, name: str, target) -> None:
        """A Target from tracker ``name`` (the name comes from the key, not the payload)."""
        rec = self._records.setdefault(name, _TrackerRecord())
        stamp = float(target.stamp)
        if rec.last_stamp is not None and stamp < rec.last_stamp:
            return  # out of order: older than what we have; ignore rather than rewind
        rec.last_stamp = stamp
        if rec.announced is False and rec.alive is False:
            rec.alive = True
        if target.found and target.confidence >= self.min_confidence and math.isfinite(target.distance_m):
            rec.last_found = stamp
            rec.pending.append(target)
            del rec.pending[:-8]  # a tracker that floods must not grow memory

    def set_alive(self, name: str, alive: bool) -> None:
        rec = self._records.setdefault(name, _TrackerRecord())
        rec.alive = alive
        if alive:
            rec.announced = True
        else:
            rec.pending.clear()
            # Forget its freshness: when it comes back it must speak again first.
            rec.last_stamp = None
            rec.last_found = None

    # --- queries -----------------------------------------------------------

    def alive_names(self) -> list[str]:
        return sorted(n for n, r in self._records.items() if r.alive and (r.announced or r.last_stamp is not None))

    def fresh_names(self, now: float) -> list[str]:
        return [n for n in self._ordered() if self._fresh(n, now)]

    def _fresh(self, name: str, now: float) -> bool:
        rec = self._records.get(name)
        return bool(rec and rec.alive and rec.last_stamp is not None and now - rec.last_stamp <= self.stale_s)

    def _sees(self, name: str, now: float, within: float) -> bool:
        rec = self._records[name]
        return rec.last_found is not None and now - rec.last_found <= within

    def _ordered(self) -> list[str]:
        listed = [n for n in self.policy.order if n in self._records]
        others = sorted(n for n in self._records if n not in self.policy.order)
        return listed + others

    def _choose(self, now: float) -> str:
        fresh = self.fresh_names(now)
        if not fresh:
            return ""
        first = fresh[0]
        if self._sees(first, now, self.fallback_s):
            return first
        for name in fresh[1:]:
            if self._sees(name, now, self.fallback_s):
                return name
        return first

    # --- the filter --------------------------------------------------------

    def update(self, now: float) -> Optional[Leader]:
        """Fold in pending measurements and return the leader, or None when not seen for ``hold_s``."""
        if self.policy.mode == "fuse":
            users = [n for n in self.fresh_names(now)]
            self.in_use = "+".join(n for n in users if self._sees(n, now, self.hold_s)) or (users[0] if users else "")
        else:
            self.in_use = self._choose(now)
            users = [self.in_use] if self.in_use else []
        measurements = []
        for name, rec in self._records.items():
            if name in users:
                measurements += [(t.stamp, name, t) for t in rec.pending]
            rec.pending.clear()  # measurements of trackers not in use are dropped, not saved for later
        # In time order, and by tracker name within a frame, not in the order the trackers first spoke in: that
        # order changes the filter's last bits, which a replay cannot know, and the trail's pure pursuit (the
        # first point beyond its look-ahead) can turn on them: robotarium1 s12 replayed with DOLO's measurements
        # first gave the live commands, with ArUco's first a different one from frame 506 on.
        measurements.sort(key=lambda m: (m[0], m[1]))
        contrib = []
        for stamp, name, t in measurements:
            self._predict_to(stamp)
            sigma = self.measurement_sigmas(name, t)
            self._distance.update(t.distance_m, sigma.distance_m)
            self._bearing.update(t.bearing_rad, sigma.bearing_rad)
            self._yaw.update(t.yaw_rad, sigma.yaw_rad)
            self._last_seen = stamp
            contrib.append(name)
        if contrib:
            self._last_contrib = tuple(dict.fromkeys(contrib))
        self._predict_to(now)
        if self._last_seen is None or now - self._last_seen > self.hold_s:
            if self._last_seen is not None and now - self._last_seen > 2 * self.hold_s:
                self._reset_filter()
            return None
        return Leader(
            distance_m=max(0.0, self._distance.x[0]),
            distance_rate_mps=self._distance.x[1],
            bearing_rad=self._bearing.x[0],
            yaw_rad=self._yaw.x[0],
            seen_at=self._last_seen,
            trackers=self._last_contrib,
        )

    def measurement_sigmas(self, name: str, target) -> Noise:
        """The 1-sigma noise a Target is filtered with: this tracker's configured noise widened by
        1/sqrt(confidence) (a low confidence widens the noise rather than being ignored); under
        ``fuse``, what the tracker stated for this measurement (Target.*_sigma_*, already scaled by
        its confidence) where it stated it. ``prefer`` filters one tracker at a time, with the noise
        the planner was tuned with; ``fuse`` weighs two against each other, which only their own
        error models can do."""
        n = self.noise.get(name, Noise())
        scale = 1.0 / math.sqrt(max(target.confidence, self.min_confidence))
        if self.policy.mode != "fuse":
            return Noise(n.distance_m * scale, n.bearing_rad * scale, n.yaw_rad * scale)
        return Noise(
            distance_m=target.distance_sigma_m or n.distance_m * scale,
            bearing_rad=target.bearing_sigma_rad or n.bearing_rad * scale,
            yaw_rad=target.yaw_sigma_rad or n.yaw_rad * scale,
        )

    def _predict_to(self, t: float) -> None:
        if self._filter_t is None:
            self._filter_t = t
            return
        dt = t - self._filter_t
        if dt > 0:
            for kf in (self._distance, self._bearing, self._yaw):
                kf.predict(dt)
            self._filter_t = t

    def _reset_filter(self) -> None:
        for kf in (self._distance, self._bearing, self._yaw):
            kf.reset()
        self._last_seen = None
