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
    """The following gap: camera to the leader's rear (its marker), in a straight line, as the trackers
    measure it and the sim scores it. On a straight that is the distance along the lane; round a bend it is
    the chord, shorter: the planner holds the gap along the leader's trail there (gap.along_trail_in_bends)
    and the chord comes out 0.31-0.35 m, below the band, when the trail's gap is 0.45."""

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


@dataclass(frozen=True)
class RobotResponse:
    """How the follower answers a command, for every service that dead-reckons our own motion.

    Measured on the sim's DB18 model (services/sim/kinematics.py): a command acts after a dead time
    (the simulator's delay), then the forward speed and the yaw rate settle with first-order lags.
    The planner's odometry and the DOLO tracker's ego-motion integrate the same response, so they
    cannot disagree about where we went. All zero: a command is taken as done at once.
    """

    delay_s: float = 0.15
    tau_v_s: float = 0.20
    tau_w_s: float = 0.25


LEADER_MARKER = MarkerSpec()
LEADER_BODY = LeaderBody()
FOLLOW_GAP = GapSpec()
FOLLOWER_RESPONSE = RobotResponse()
