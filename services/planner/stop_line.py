"""The next stop line: confirmed by sightings, then counted down by odometry.

The camera loses a stop line some 0.2 m before the axle reaches it, so the
distance seen last is carried on by the odometry. A line must be seen
``intersection.min_sightings`` frames in a row at consistent distances before
it counts (one red blob is not a line), and once confirmed a red line seen
elsewhere (a cross street's) must not restart the count. A line long passed,
or one not seen again while the camera must still see it, is forgotten: it was
a false sighting. After a manoeuvre the far side's lines are ignored for
``intersection.cooldown_m``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from services.planner.params import Intersection

SAME_LINE_M = 0.15  # two sightings this close (after the countdown) are the same line
PASSED_M = -0.3  # a line this far behind the axle was not taken: a false sighting


@dataclass
class StopLine:
    remaining_m: float  # axle to the line at the sighting
    at_distance: float  # odometry distance at that sighting
    sightings: int

    def remaining(self, distance: float) -> float:
        """Axle to the line now, ``distance`` being the odometry distance now."""
        return self.remaining_m - (distance - self.at_distance)


class StopLineCountdown:
    def __init__(self, p: Intersection):
        self.p = p
        self.line: Optional[StopLine] = None
        self.cooldown_until_m = -1.0

    def sighted(self, remaining_m: float, distance: float) -> Optional[StopLine]:
        """A stop line ``remaining_m`` ahead of the axle in this frame's lane estimate.

        Returns the line when this sighting leaves it confirmed (for the manoeuvre
        detector to place the intersection), else None.
        """
        if distance < self.cooldown_until_m:
            return None
        line = self.line
        same = line is not None and abs(line.remaining(distance) - remaining_m) < SAME_LINE_M
        if (line is not None and not same and line.sightings >= self.p.min_sightings
                and line.remaining(distance) > PASSED_M):
            # A confirmed line is counted down by odometry; a red line elsewhere (a cross street's,
            # seen as we near ours) must not restart the count and make us miss ours.
            return None
        self.line = StopLine(remaining_m, distance, line.sightings + 1 if same else 1)
        return self.line if self.line.sightings >= self.p.min_sightings else None

    def remaining(self, distance: float) -> Optional[float]:
        """Axle to the confirmed line, or None. Forgets a line that has turned out false (see the module)."""
        line = self.line
        if line is not None and line.remaining(distance) < PASSED_M:
            self.line = None  # long passed without being taken (a false sighting): forget it
            return None
        if (line is not None and line.remaining(distance) > self.p.visible_m
                and distance - line.at_distance > self.p.unseen_m):
            # Still far enough ahead that the camera must see it, yet not seen again for a while:
            # it was something else (a red object), not paint. A real line comes back if it is one.
            self.line = None
            return None
        if line is None or line.sightings < self.p.min_sightings:
            return None
        return line.remaining(distance)

    def taken(self) -> None:
        """The manoeuvre at this line has started: the line is behind us."""
        self.line = None

    def crossed(self, distance: float) -> None:
        """The manoeuvre is over: no line is pending, and the far side's are ignored for a while."""
        self.line = None
        self.cooldown_until_m = distance + self.p.cooldown_m
