"""What every tracker mode shares: the estimate it returns and the estimator
protocol. The camera a mode is given is shared.camera's; the table of modes is
in modes.py.

A mode is a pure estimator: ``estimate(bgr, camera, stamp, motion) -> Estimate``, no bus,
no Zenoh, so it can be tested on one image. ``motion`` is the camera's own motion since the
last frame (ego_motion.CameraMotion) for a mode that asks for it (modes.Mode.uses_motion),
else None. The node does the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Protocol

import numpy as np

from shared import bins, schema
from shared.camera import Camera


@dataclass
class Estimate:
    """One frame's answer from a tracker mode, in the follower's frame.

    The first fields every mode gives. The rest are what a detector may give of
    its own (a box, a class, bins it classified itself); left at their
    defaults, ``to_target`` derives them: the box from the corners, the bins
    from distance and yaw.
    """

    found: bool
    distance_m: float = 0.0
    bearing_rad: float = 0.0  # + leader to the follower's left
    yaw_rad: float = 0.0  # leader heading relative to the follower, + turned left
    confidence: float = 0.0
    corners: list[list[float]] = field(default_factory=list)  # marker corners (x, y) px
    reprojection_error_px: float = 0.0
    ambiguous: bool = False  # the pose had two near-equal solutions (diagnostics)
    box: Optional[schema.Box] = None  # the detector's own box, px; None: the corners' bounds
    label: str = ""  # the detector's class for the box; "" is "leader"
    distance_bin: Optional[int] = None  # shared.bins index the detector classified; None: from distance_m
    distance_bin_probs: list[float] = field(default_factory=list)  # one per bin, when classified
    rotation_bin: Optional[int] = None  # likewise, None: from yaw_rad
    rotation_bin_probs: list[float] = field(default_factory=list)
    # The mode's stated 1-sigma uncertainty (0: unstated), for the planner's fuse policy.
    distance_sigma_m: float = 0.0
    bearing_sigma_rad: float = 0.0
    yaw_sigma_rad: float = 0.0
    track_id: int = 0  # which leader, for a mode that chooses among several robots (association.py)
    track_event: str = ""  # "", "acquired", "switched", "lost" (see schema.Target)
    # Everything a detector saw this frame (schema.Sighting), published on tracker.objects; None: the mode
    # does not detect objects and publishes no sightings.
    sightings: Optional[list[schema.Sighting]] = None

    def image_box(self) -> Optional[schema.Box]:
        """The detector's box if it gave one, else the corners' bounding box."""
        label = self.label or "leader"
        if self.box is not None:
            b = self.box
            return b if b.label == label else schema.Box(x0=b.x0, y0=b.y0, x1=b.x1, y1=b.y1, label=label)
        if not self.corners:
            return None
        xs = [c[0] for c in self.corners]
        ys = [c[1] for c in self.corners]
        return schema.Box(x0=min(xs), y0=min(ys), x1=max(xs), y1=max(ys), label=label)

    def to_target(self, tracker: str, seq: int, stamp: float, processing_ms: float) -> schema.Target:
        """The bus message. Bins the estimator did not classify come from
        shared.bins, so every tracker's bins mean the same."""
        if not self.found:
            return schema.Target(tracker=tracker, found=False, seq=seq, stamp=stamp, processing_ms=processing_ms,
                                 track_id=self.track_id, track_event=self.track_event)
        distance_bin = bins.distance_bin(self.distance_m) if self.distance_bin is None else self.distance_bin
        rotation_bin = bins.rotation_bin(self.yaw_rad) if self.rotation_bin is None else self.rotation_bin
        return schema.Target(
            tracker=tracker, found=True, seq=seq, stamp=stamp,
            distance_m=self.distance_m, bearing_rad=self.bearing_rad, yaw_rad=self.yaw_rad,
            distance_bin=distance_bin, rotation_bin=rotation_bin,
            confidence=min(1.0, max(0.0, self.confidence)), box=self.image_box(), corners=self.corners,
            reprojection_error_px=self.reprojection_error_px, processing_ms=processing_ms,
            distance_bin_probs=list(self.distance_bin_probs), rotation_bin_probs=list(self.rotation_bin_probs),
            distance_sigma_m=self.distance_sigma_m, bearing_sigma_rad=self.bearing_sigma_rad,
            yaw_sigma_rad=self.yaw_sigma_rad, track_id=self.track_id, track_event=self.track_event,
        )

    def to_sightings(self, tracker: str, seq: int, stamp: float) -> Optional[schema.Sightings]:
        """The tracker.objects message, or None for a mode that detects no objects."""
        if self.sightings is None:
            return None
        return schema.Sightings(tracker=tracker, seq=seq, stamp=stamp, objects=list(self.sightings))


def float_group(cls, group: Optional[dict], prefix: str):
    """A frozen dataclass of float fields from a defaults.yaml group; an unknown key is an error naming it
    (``prefix.key``) and the known ones."""
    group = dict(group or {})
    unknown = set(group) - set(cls.__dataclass_fields__)
    if unknown:
        raise ValueError(f"{prefix}.{f', {prefix}.'.join(sorted(unknown))}: unknown key "
                         f"(known: {', '.join(cls.__dataclass_fields__)})")
    return cls(**{k: float(v) for k, v in group.items()})


@dataclass(frozen=True)
class Uncertainty:
    """A mode's stated 1-sigma error model, its ``uncertainty`` group in defaults.yaml.

    distance: base + per_m * d + per_m2 * d^2; bearing: fixed; yaw: base + per_m * d; all divided
    by sqrt(confidence), so a weak measurement counts less in the planner's ``fuse``.
    """

    distance_m: float = 0.0
    distance_per_m: float = 0.0
    distance_per_m2: float = 0.0
    bearing_rad: float = 0.0
    yaw_rad: float = 0.0
    yaw_per_m: float = 0.0

    @classmethod
    def from_params(cls, group: Optional[dict]) -> "Uncertainty":
        return float_group(cls, group, "uncertainty")

    def sigmas(self, distance_m: float, confidence: float) -> tuple[float, float, float]:
        """(distance, bearing, yaw) sigmas for a measurement at this range and confidence."""
        weight = 1.0 / math.sqrt(max(confidence, 1e-3))
        d = max(0.0, distance_m)
        return ((self.distance_m + self.distance_per_m * d + self.distance_per_m2 * d * d) * weight,
                self.bearing_rad * weight, (self.yaw_rad + self.yaw_per_m * d) * weight)


class Estimator(Protocol):
    def estimate(self, bgr: np.ndarray, camera: Camera, stamp: float, motion=None) -> Estimate: ...

    def reset(self) -> None:
        """Forget history (a new episode, a jump back in time)."""
