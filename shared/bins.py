"""The paper's five distance bins and five rotation bins, defined once.

Every tracker (ArUco, DOLO) and every dataset label uses these edges, so a bin
means the same thing wherever it appears. Bin -1 is "unknown" (nothing seen, or
a value that is not a finite number), matching ``schema.Bin``.

Pure Python on purpose: the sim's environment (numpy 1.23, no OpenCV) and the
DOLO training code import this too.

Distance is the camera to the leader's rear marker centre, in metres. The edges
bracket the follower's working range: the planner keeps a gap of a few tens of
centimetres, and a 5 cm marker is about 15 px wide at 1 m on the sim's
640x480, 75 degree camera, where the ArUco tracker's range ends.

Rotation is the leader's heading relative to the follower (``Target.yaw_rad``),
positive turned LEFT. Bin 0 is "very left" (yaw well above zero), bin 4 is
"very right" (yaw well below zero), so the index runs left to right as a person
reads the labels.

Beyond +-90 degrees (an object facing the camera) the yaw is folded back about the
line across the view: the bin is that of atan2(sin yaw, |cos yaw|), which way the
object is turned across the line of sight, so 150 degrees (facing us, turned to its
left) is "left" like 30 degrees, and 180 degrees is "center" like 0. Without the fold
the bins would jump from "very left" to "very right" at 180 degrees, where frames a
degree apart look the same; with it the bin is a continuous function of the yaw.
A follower's leader (seen from behind) never reaches the fold; the front/back
ambiguity is left to the continuous yaw (sin, cos), which has no wrap at all.
"""

from __future__ import annotations

import bisect
import math
from typing import Optional

UNKNOWN = -1

DISTANCE_LABELS = ("very close", "close", "medium", "far", "very far")
# Upper edges of bins 0..3, metres, increasing; bin 4 is everything beyond.
DISTANCE_EDGES_M = (0.25, 0.45, 0.70, 1.00)

ROTATION_LABELS = ("very left", "left", "center", "right", "very right")
# Edges on |yaw|, degrees: |yaw| <= 10 is "center", 10 < |yaw| <= 30 is "left" or
# "right" by its sign, beyond 30 is "very left" or "very right". Symmetric, so a
# mirrored image gets the mirrored bin.
ROTATION_EDGES_DEG = (10.0, 30.0)
ROTATION_EDGES_RAD = tuple(math.radians(e) for e in ROTATION_EDGES_DEG)


def _as_finite(value) -> Optional[float]:
    """A plain float, or None for None, NaN, inf or a non-number (numpy scalars pass)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def distance_bin(distance_m: Optional[float]) -> int:
    """0 (very close) .. 4 (very far); -1 for None, NaN or a negative distance."""
    distance_m = _as_finite(distance_m)
    if distance_m is None or distance_m < 0:
        return UNKNOWN
    # A value exactly on an edge belongs to the farther bin.
    return bisect.bisect_right(DISTANCE_EDGES_M, distance_m)


def rotation_bin(yaw_rad: Optional[float]) -> int:
    """0 (very left) .. 4 (very right) from relative yaw, + left; -1 if unknown."""
    yaw_rad = _as_finite(yaw_rad)
    if yaw_rad is None:
        return UNKNOWN
    # Wrap to (-pi, pi] and fold |yaw| > 90 degrees back across the line of sight (see the module docstring).
    yaw = math.atan2(math.sin(yaw_rad), abs(math.cos(yaw_rad)))
    centre, side = ROTATION_EDGES_RAD
    magnitude = abs(yaw)
    if magnitude <= centre:
        return 2
    if magnitude <= side:
        return 1 if yaw > 0 else 3
    return 0 if yaw > 0 else 4


def label_bins(label: dict) -> tuple[int, int]:
    """(distance bin, rotation bin) of a dataset label: from its distance_m and yaw_rad where they are
    known (so that a set generated under older bin edges reads with today's), else its stored bins."""
    stored_d, stored_r = label.get("distance_bin"), label.get("rotation_bin")
    d = distance_bin(label.get("distance_m"))
    r = rotation_bin(label.get("yaw_rad"))
    return (d if d != UNKNOWN or stored_d is None else int(stored_d),
            r if r != UNKNOWN or stored_r is None else int(stored_r))


def distance_label(index: int) -> str:
    return DISTANCE_LABELS[index] if 0 <= index < len(DISTANCE_LABELS) else "unknown"


def rotation_label(index: int) -> str:
    return ROTATION_LABELS[index] if 0 <= index < len(ROTATION_LABELS) else "unknown"
