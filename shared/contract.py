"""Values that two services must agree on, defined once.

The sim draws the leader's rear marker and the ArUco tracker looks for it; the
planner keeps a gap and the sim scores the episode against the same gap. Each
such value lives here and nowhere else, so the two sides cannot drift apart.
Pure Python: it imports in the sim's environment too.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MarkerSpec:
    """The 4x4 ArUco marker on the leader's rear face."""

    dictionary: str = "DICT_4X4_50"
    id: int = 0
    size_m: float = 0.05  # the black square's side, without the white margin


@dataclass(frozen=True)
class GapSpec:
    """The following gap: camera to the leader's rear, along the lane."""

    target_m: float = 0.45
    band_m: float = 0.10  # "in band" is target +/- band

    def in_band(self, gap_m: float) -> bool:
        return abs(gap_m - self.target_m) <= self.band_m


@dataclass(frozen=True)
class LeaderBody:
    """Where the marker sits on the leader, which is where every tracker measures the gap to.

    A tracker that sees the whole robot (DOLO) estimates its centre and converts
    to this point with the estimated heading, so ``Target.distance_m`` is the same
    quantity for every tracker. The sim mounts the marker here.
    """

    centre_to_rear_m: float = 0.1015  # mesh-box centre to the marker plane, just behind the rear face (0.1005)
    marker_height_m: float = 0.07  # the marker's centre above the floor


LEADER_MARKER = MarkerSpec()
LEADER_BODY = LeaderBody()
FOLLOW_GAP = GapSpec()
