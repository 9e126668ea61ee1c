"""What every tracker mode shares: the estimate it returns and the estimator
protocol. The camera a mode is given is shared.camera's; the table of modes is
in modes.py.

A mode is a pure estimator: ``estimate(bgr, camera, stamp) -> Estimate``, no bus,
no Zenoh, so it can be tested on one image. The node does the rest.
"""

from __future__ import annotations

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
            return schema.Target(tracker=tracker, found=False, seq=seq, stamp=stamp,
                                 processing_ms=processing_ms)
        distance_bin = bins.distance_bin(self.distance_m) if self.distance_bin is None else self.distance_bin
        rotation_bin = bins.rotation_bin(self.yaw_rad) if self.rotation_bin is None else self.rotation_bin
        return schema.Target(
            tracker=tracker, found=True, seq=seq, stamp=stamp,
            distance_m=self.distance_m, bearing_rad=self.bearing_rad, yaw_rad=self.yaw_rad,
            distance_bin=distance_bin, rotation_bin=rotation_bin,
            confidence=min(1.0, max(0.0, self.confidence)), box=self.image_box(), corners=self.corners,
            reprojection_error_px=self.reprojection_error_px, processing_ms=processing_ms,
            distance_bin_probs=list(self.distance_bin_probs), rotation_bin_probs=list(self.rotation_bin_probs),
        )


class Estimator(Protocol):
    def estimate(self, bgr: np.ndarray, camera: Camera, stamp: float) -> Estimate: ...

    def reset(self) -> None:
        """Forget history (a new episode, a jump back in time)."""
