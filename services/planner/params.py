"""The planner's parameters, typed: defaults.yaml (and --params/--set over it) converted into frozen structs.

A struct per YAML group, a field per key: a key the structs do not name, a
missing one or a value of the wrong type is an error naming the key, at start.
The gap the follower keeps is shared with the sim's score, so it lives in
shared/contract.py and is filled in here, under ``gap``, before overrides
apply (``--set gap.target_m=0.5`` still works for an experiment); so is the robot's
response to a command (``robot``), which the DOLO tracker's ego-motion integrates too.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Literal, Optional

import msgspec

from shared.contract import FOLLOW_GAP, FOLLOWER_RESPONSE
from shared.params import convert_params, load_params

DEFAULTS = Path(__file__).with_name("defaults.yaml")
FROM_CONTRACT = {
    "gap": {"target_m": FOLLOW_GAP.target_m, "band_m": FOLLOW_GAP.band_m},
    "robot": {"delay_s": FOLLOWER_RESPONSE.delay_s, "tau_v_s": FOLLOWER_RESPONSE.tau_v_s,
              "tau_w_s": FOLLOWER_RESPONSE.tau_w_s},
}

Action = Literal["LEFT", "RIGHT", "STRAIGHT"]


class _Group(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """One YAML group: every key required (the defaults file has them all), no unknown ones."""


class Noise(_Group):
    distance_m: float
    bearing_rad: float
    yaw_rad: float


class Trackers(_Group):
    policy: str
    stale_s: float
    hold_s: float
    fallback_s: float
    min_confidence: float
    accel_sigma: float
    yaw_accel_sigma: float
    noise: dict[str, Noise]

    def __post_init__(self) -> None:
        if "default" not in self.noise:
            raise ValueError("trackers.noise needs a 'default' entry (for tracker names it does not list)")


class Watchdog(_Group):
    stale_s: float
    lane_lost_s: float
    max_dt_s: float


class PerAction(_Group):
    """A value per manoeuvre."""

    LEFT: float
    RIGHT: float
    STRAIGHT: float

    def of(self, action: str) -> float:
        return {"LEFT": self.LEFT, "RIGHT": self.RIGHT, "STRAIGHT": self.STRAIGHT}[action]


class Speed(_Group):
    cruise_mps: float
    max_mps: float
    approach_mps: float
    approach_min_mps: float
    turn_mps: float
    catch_up_mps: PerAction
    accel_mps2: float
    decel_mps2: float


class Gap(_Group):
    target_m: float
    band_m: float
    kp: float
    rate_gain: float
    too_close_m: float
    resume_m: float
    too_close_fresh_s: float
    along_trail_in_bends: bool
    roll_behind_turning_leader: bool
    standstill_m: float
    stop_time_s: float


class Leader(_Group):
    unseen_s: float
    lost_s: float
    search_m: float
    search_mps: float
    standing_mps: float
    reckon_out_of_view: bool
    standing_hold_s: float


class Lane(_Group):
    kp: float
    ki: float
    kd: float
    lookahead_m: float
    omega_max: float
    i_limit: float
    d_tau_s: float
    min_speed_mps: float
    schedule_mps: float
    curvature_feedforward: float
    curvature_lead_s: float


class Intersection(_Group):
    approach_m: float
    min_sightings: int
    trigger_m: float
    visible_m: float
    unseen_m: float
    entry_offset_m: float
    entry_from_leader: bool
    tile_m: float
    lane_offset_m: float
    run_out_m: float
    finish_m: float
    cooldown_m: float
    lookahead_m: PerAction
    default_action: Action
    pursue_predicted: bool
    pause_s: float
    rest_mps: float
    wait_s: float
    max_path_time_s: float


class Road(_Group):
    use_grid: bool
    heading_sigma_deg: float
    drift_per_rad: float
    drift_deg_per_sqrt_m: float
    gate_sigmas: float
    start_sigma_deg: float
    min_confidence: float
    max_heading_rad: float
    min_stop_line_m: float
    memory_m: float
    approach_on_grid: bool


class Manoeuvre(_Group):
    turn_deg: float
    straight_deg: float
    lost_turn_deg: float
    straight_m: float
    window: int
    min_samples: int
    history_s: float
    lost_s: float
    edge_bearing_deg: float


class NodeParams(_Group):
    sync_wait_s: float
    lockstep_sync_wait_s: float
    state_hz: float


class Driving(_Group):
    straight_max_radps: float

    def straight(self, omega_radps: float) -> bool:
        """Our yaw rate says we drive straight on (not round a bend)."""
        return abs(omega_radps) <= self.straight_max_radps


class Robot(_Group):
    delay_s: float
    tau_v_s: float
    tau_w_s: float


class Trail(_Group):
    enabled: bool
    lookahead_m: float
    spacing_m: float
    max_age_s: float
    extend_after_s: float
    bend_min_deg: float
    bend_run_out_m: float
    bridge_m: float
    lane_guard_m: float
    lane_release_m: float
    lane_guard_confidence: float
    lane_guard_hold_confidence: float


class Obstacles(_Group):
    enabled: bool
    labels: list[str]
    stop_m: float
    half_width_m: float
    robots: bool
    robot_stop_m: float
    robot_half_width_m: float
    min_frames: int
    stale_s: float
    clear_s: float


class PlannerParams(_Group):
    trackers: Trackers
    watchdog: Watchdog
    speed: Speed
    gap: Gap
    leader: Leader
    lane: Lane
    intersection: Intersection
    road: Road
    manoeuvre: Manoeuvre
    node: NodeParams
    robot: Robot
    driving: Driving
    trail: Trail
    obstacles: Obstacles


def load(params_file: Optional[str] = None, sets: Iterable[str] = ()) -> PlannerParams:
    """The defaults, the contract's gap, then ``--params FILE`` and ``--set KEY=VALUE`` over them."""
    raw = load_params(DEFAULTS, params_file, sets, fill=FROM_CONTRACT)
    return convert_params(raw, PlannerParams)
