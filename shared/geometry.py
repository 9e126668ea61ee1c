"""Plane geometry every part shares."""

from __future__ import annotations

import math


def wrap_angle(angle: float) -> float:
    """An angle wrapped to (-pi, pi]."""
    a = math.fmod(angle + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi
