"""The road grid: every road's direction in the odometry frame, from good lane estimates.

Pure and small: the planner core folds lane estimates in and asks it for the road
at a stop line, where the lane estimate itself is weakest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from shared.geometry import wrap_angle

QUARTER = math.pi / 2


def wrap_quarter(angle: float) -> float:
    """An angle folded into [-pi/4, pi/4): directions a quarter turn apart count as the same."""
    return (angle + QUARTER / 2) % QUARTER - QUARTER / 2


@dataclass
class RoadGrid:
    """Duckietown's roads run along a square grid. In the odometry frame that grid has one
    orientation, known up to a quarter turn and drifting only as slowly as the odometry's heading.
    Filtered over many good lane estimates on straight road it gives every road's direction,
    including the one at a stop line, where the lane lines end and single estimates go wrong.
    The odometry starts on a straight lane, along it: the grid starts at 0.

    The angle is a one-state Kalman filter. Its variance grows as the odometry's heading drifts:
    with our own turning above all (``predict``). A road direction off the grid by more than the
    gate is not along it and is left out: the road of a curve tile, where the robot can stand
    still and be given good estimates, 20 degrees off the grid (udem1 seed 2, DOLO: the old
    fixed-weight average moved 19 degrees in 20 frames there, and the approach to the next
    stop line steered 12-16 degrees off the road)."""

    angle: float = 0.0  # in [-pi/4, pi/4)
    variance: float = math.radians(2.0) ** 2  # of ``angle``, rad^2
    # (x, y, odometry distance, road direction): a lane-centre point, and the road it lies on
    centre: Optional[tuple[float, float, float, float]] = None

    def predict(self, turned_rad: float, driven_m: float, drift_per_rad: float, drift_var_per_m: float) -> None:
        """The odometry moved on: its heading, and so the grid in its frame, is less certain."""
        self.variance += (drift_per_rad * turned_rad) ** 2 + drift_var_per_m * abs(driven_m)

    def fold_in(self, road_theta: float, measurement_var: float, gate_sigmas: float) -> bool:
        """One road direction measured; False (and nothing changed) when it is outside the gate."""
        innovation = wrap_quarter(road_theta - self.angle)
        spread = self.variance + measurement_var
        if innovation * innovation > gate_sigmas * gate_sigmas * spread:
            return False
        gain = self.variance / spread
        self.angle = wrap_quarter(self.angle + gain * innovation)
        self.variance *= 1.0 - gain
        return True

    def road(self, heading: float) -> float:
        """The grid direction nearest ``heading``."""
        return self.angle + round((heading - self.angle) / QUARTER) * QUARTER

    def offset_of(self, x: float, y: float, road: float, now_distance: float, memory_m: float) -> Optional[float]:
        """Lateral offset (+ left) of (x, y) from the last lane-centre point, if it is recent and lies on
        ``road``. A point left on another road (a bend's first half, before the heading passed 45 degrees)
        says nothing about this one's lane: measured against it, the offset is a tile's width off."""
        if self.centre is None or now_distance - self.centre[2] > memory_m:
            return None
        cx, cy, _, centre_road = self.centre
        if abs(wrap_angle(road - centre_road)) >= QUARTER / 2:
            return None
        return -(x - cx) * math.sin(road) + (y - cy) * math.cos(road)
