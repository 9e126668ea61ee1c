"""What every tracker mode shares: the estimate it returns, and the table of
modes the node picks from. The camera a mode is given is shared.camera's.

A mode is a pure estimator: ``estimate(bgr, camera, stamp) -> Estimate``, no bus,
no Zenoh, so it can be tested on one image. The node does the rest.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional, Protocol

import numpy as np

from shared import bins, schema
from shared.camera import Camera


@dataclass
class Estimate:
    """One frame's answer from a tracker mode, in the follower's frame."""

    found: bool
    distance_m: float = 0.0
    bearing_rad: float = 0.0  # + leader to the follower's left
    yaw_rad: float = 0.0  # leader heading relative to the follower, + turned left
    confidence: float = 0.0
    corners: list[list[float]] = field(default_factory=list)  # (x, y) px
    reprojection_error_px: float = 0.0
    ambiguous: bool = False  # the pose had two near-equal solutions (diagnostics)

    def box(self) -> Optional[schema.Box]:
        if not self.corners:
            return None
        xs = [c[0] for c in self.corners]
        ys = [c[1] for c in self.corners]
        return schema.Box(x0=min(xs), y0=min(ys), x1=max(xs), y1=max(ys), label="leader")

    def to_target(self, tracker: str, seq: int, stamp: float, processing_ms: float) -> schema.Target:
        """The bus message; bins come from shared.bins so every tracker agrees."""
        if not self.found:
            return schema.Target(tracker=tracker, found=False, seq=seq, stamp=stamp,
                                 processing_ms=processing_ms)
        return schema.Target(
            tracker=tracker, found=True, seq=seq, stamp=stamp,
            distance_m=self.distance_m, bearing_rad=self.bearing_rad, yaw_rad=self.yaw_rad,
            distance_bin=bins.distance_bin(self.distance_m), rotation_bin=bins.rotation_bin(self.yaw_rad),
            confidence=min(1.0, max(0.0, self.confidence)), box=self.box(), corners=self.corners,
            reprojection_error_px=self.reprojection_error_px, processing_ms=processing_ms,
        )


class Estimator(Protocol):
    def estimate(self, bgr: np.ndarray, camera: Camera, stamp: float) -> Estimate: ...

    def reset(self) -> None:
        """Forget history (a new episode, a jump back in time)."""




def _make_aruco(params: dict) -> Estimator:
    from services.tracker.aruco import ArucoEstimator

    return ArucoEstimator.from_params(params)


# mode name -> factory(params of that mode). DOLO adds itself here.
MODES: dict[str, Callable[[dict], Estimator]] = {
    "aruco": _make_aruco,
}
