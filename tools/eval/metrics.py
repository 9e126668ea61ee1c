"""Metrics of one recorded episode, and of a suite of them, from the Episode alone.

Pure: numpy, the standard library and shared.* (yaml only to read the planner's
stop distance). Nothing here talks to the bus or the sim, so a recording scores
the same on any machine, any day.

Definitions follow the sim's own scorecard (services/sim/summary.py) where it
has one: turns come from the "leave" events, k-th follower turn against k-th
leader turn; a collision or off-road is counted at its onset (the first frame
of a run of touching frames); the gap band and its warm-up are FOLLOW_GAP's and
summary.py's. Every value that cannot be computed is None (JSON null), never
NaN, and floats are rounded to 4 decimals.

Time: each truth frame stands for the sim time since the frame before it
(``dt[i] = stamp[i] - stamp[i-1]``, 0 for the first), so "seconds with X" is the
sum of dt over the frames showing X.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from pathlib import Path
from statistics import median
from typing import Iterable, Optional

import numpy as np

from shared import schema
from shared.contract import FOLLOW_GAP
from shared.geometry import wrap_angle
from tools.eval.episode import Episode

PLANNER_DEFAULTS = Path(__file__).resolve().parents[2] / "services" / "planner" / "defaults.yaml"
INTERSECTION_KINDS = ("3way_left", "3way_right", "4way")  # services/sim/route.py's (not imported: that is sim code)
LANE_KINDS = ("straight", "curve", "intersection", "other")
DIGITS = 4


def _planner_too_close_m(default: float = 0.25) -> float:
    """The planner's gap.too_close_m (below it the planner stops): the same line the safety metric draws."""
    try:
        import yaml

        return float(yaml.safe_load(PLANNER_DEFAULTS.read_text())["gap"]["too_close_m"])
    except (OSError, KeyError, TypeError, ValueError, ImportError):
        return default  # the value in defaults.yaml when this was written


@dataclass(frozen=True)
class MetricsConfig:
    """Every threshold the metrics use, with where it comes from."""

    # The start (robots placed, not yet moving) is not scored: services/sim/summary.py's warmup_s.
    warmup_s: float = 1.0
    # A route "completes" only if the leader left at least this many intersections: fewer says little.
    min_intersections: int = 4
    # Camera to the leader's marker below which the planner stops (leader_too_close).
    stop_distance_m: float = field(default_factory=_planner_too_close_m)
    # The gap the planner keeps and the sim scores: shared/contract.py FOLLOW_GAP.
    gap_target_m: float = FOLLOW_GAP.target_m
    gap_band_m: float = FOLLOW_GAP.band_m
    # Lane geometry. None: the map's tile size (gym-duckietown's 0.585 m by default).
    tile_size_m: Optional[float] = None
    # Duckietown paint: a white edge line 0.048 m wide at the tile's edge, a yellow centre line 0.025 m wide
    # on the tile's middle (gym-duckietown's textures draw them so).
    white_line_m: float = 0.048
    yellow_line_m: float = 0.025
    # The right-lane curve that GroundTruth.lane_offset_m is measured from lies 0.20 of a tile from the
    # road's middle (gym-duckietown's get_curve control points, +-0.20), not on the painted lane's centre.
    lane_curve_frac: float = 0.20
    # Half the Duckiebot's body width: gym-duckietown's ROBOT_WIDTH is 0.13 + 0.02, the 0.02 being a
    # collision margin, so the body (wheels outside included) is 0.13 m wide.
    robot_half_width_m: float = 0.065
    percentile: float = 95.0  # the "p95" of every *_p95 value


# --- small helpers ------------------------------------------------------------------------


STOP_MPS = (0.01, 0.05)  # a stop: below the first speed after having been above the second since the last one


def _stops(speed: np.ndarray) -> int:
    """How many times a robot came to rest (with hysteresis: a crawl that flickers about 0.01 is one stop)."""
    rest, moving = STOP_MPS
    count, under_way = 0, False
    for v in speed:
        if under_way and v < rest:
            count, under_way = count + 1, False
        elif v > moving:
            under_way = True
    return count


def _r(value) -> Optional[float]:
    """A float for JSON: rounded, None for missing or non-finite."""
    if value is None:
        return None
    value = float(value)
    return round(value, DIGITS) if math.isfinite(value) else None


def _stats(values, percentile: float) -> tuple[Optional[float], Optional[float]]:
    """(median, p-th percentile) of the finite values, or (None, None) when there are none."""
    arr = np.asarray(list(values), dtype=float)
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        return None, None
    return _r(np.median(arr)), _r(np.percentile(arr, percentile))


def _share(part: int, whole: int) -> Optional[float]:
    return _r(part / whole) if whole else None


def _onsets(flags: np.ndarray) -> np.ndarray:
    """Indices where a run of True starts (summary.py counts a multi-frame touch once; frame 0 can be one)."""
    flags = np.asarray(flags, dtype=bool)
    before = np.concatenate([[False], flags[:-1]])
    return np.flatnonzero(flags & ~before)


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of each run of True."""
    flags = np.asarray(flags, dtype=bool)
    after = np.concatenate([flags[1:], [False]])
    return list(zip(_onsets(flags).tolist(), np.flatnonzero(flags & ~after).tolist()))


def _deg(rad: float) -> float:
    return math.degrees(abs(wrap_angle(rad)))


def kind_group(kind: str) -> str:
    """A tile kind's group, as benchmarks/lane_accuracy.py groups them (its "off-road" is our "other")."""
    if "way" in kind:
        return "intersection"
    if kind.startswith("curve"):
        return "curve"
    if kind.startswith("straight"):
        return "straight"
    return "other"


@dataclass
class Frames:
    """The truth of an episode as arrays, one entry per truth frame in seq order."""

    truths: list[schema.GroundTruth]
    t: np.ndarray
    dt: np.ndarray
    seq: np.ndarray
    gap: np.ndarray
    collision: np.ndarray
    off_road: np.ndarray
    offset: np.ndarray  # truth.lane_offset_m, NaN where the sim had none (off the road)
    heading: np.ndarray  # truth.lane_heading_rad, NaN where none
    speed: np.ndarray
    leader_speed: np.ndarray
    in_intersection: np.ndarray  # the follower on an intersection tile (no lane lines painted there)

    @classmethod
    def of(cls, ep: Episode) -> "Frames":
        tr = ep.truths
        t = np.array([x.stamp for x in tr], dtype=float)
        # A stamp going back (a reset inside one recording) must not subtract time.
        dt = np.clip(np.diff(t, prepend=t[:1]), 0.0, None) if len(t) else np.zeros(0)
        nan = float("nan")
        return cls(
            truths=tr, t=t, dt=dt,
            seq=np.array([x.seq for x in tr], dtype=int),
            gap=np.array([x.leader_distance_m for x in tr], dtype=float),
            collision=np.array([x.collision for x in tr], dtype=bool),
            off_road=np.array([x.off_road for x in tr], dtype=bool),
            offset=np.array([nan if x.lane_offset_m is None else x.lane_offset_m for x in tr], dtype=float),
            heading=np.array([nan if x.lane_heading_rad is None else x.lane_heading_rad for x in tr], dtype=float),
            speed=np.array([x.follower_speed_mps for x in tr], dtype=float),
            leader_speed=np.array([x.leader_speed_mps for x in tr], dtype=float),
            in_intersection=np.array([x.follower_in_intersection for x in tr], dtype=bool),
        )

    def __len__(self) -> int:
        return len(self.truths)


def tracker_names(ep: Episode) -> list[str]:
    """Trackers that published, plus those the spec named (a tracker that never answered still counts)."""
    return sorted(set(ep.trackers) | set(ep.spec.get("trackers") or []))


def found_any(ep: Episode, names: Iterable[str], seq: int) -> bool:
    return any(getattr(ep.targets.get(n, {}).get(seq), "found", False) for n in names)


# --- route ----------------------------------------------------------------------------------


def _turns(truths: list[schema.GroundTruth]) -> dict[str, list[tuple[str, float]]]:
    """Each robot's (turn, stamp) per intersection left, from the "leave" events (as summary.py)."""
    out: dict[str, list[tuple[str, float]]] = {"leader": [], "follower": []}
    for truth in truths:
        for ev in truth.events:
            if ev.kind == "leave":
                out[ev.robot].append((ev.turn or "?", truth.stamp))
    return out


def _dedup(tiles: Iterable[tuple[tuple[int, int], float]]) -> list[tuple[tuple[int, int], float]]:
    """Consecutive repeats dropped; each kept tile with the stamp it was entered at."""
    out: list[tuple[tuple[int, int], float]] = []
    for tile, t in tiles:
        if not out or out[-1][0] != tile:
            out.append((tile, t))
    return out


def tile_sequences(ep: Episode) -> tuple[list, list]:
    """(follower, leader) tile sequences: the follower's from truth.tile, the leader's from its pose."""
    follower = _dedup((tuple(x.tile), x.stamp) for x in ep.truths if len(x.tile) == 2)
    leader = _dedup((ep.map.tile_of(x.leader.x, x.leader.y), x.stamp) for x in ep.truths)
    return follower, leader


def tile_divergence(follower: list, leader: list) -> tuple[bool, Optional[dict]]:
    """Did the follower drive the leader's tiles? Its sequence from its first visit of the leader's first
    tile on must be a prefix of the leader's (it trails, so it may not have reached the leader's last tiles).
    A follower that never reached the leader's first tile did not follow: (False, None)."""
    if not leader:
        return False, None
    start = next((k for k, (tile, _) in enumerate(follower) if tile == leader[0][0]), None)
    if start is None:
        return False, None
    for k, (tile, t) in enumerate(follower[start:]):
        lead = leader[k][0] if k < len(leader) else None  # past the leader's last tile: it overtook
        if tile != lead:
            return False, {"index": k, "follower": list(tile), "leader": list(lead) if lead else None, "t": _r(t)}
    return True, None


def _map_has_intersections(ep: Episode) -> Optional[bool]:
    if not ep.map.tiles:
        return None
    return any(tile.get("kind") in INTERSECTION_KINDS for tile in ep.map.tiles)


def route_metrics(ep: Episode, collisions: int, config: MetricsConfig) -> dict:
    turns = _turns(ep.truths)
    lead = [turn for turn, _ in turns["leader"]]
    foll = [turn for turn, _ in turns["follower"]]
    wrong = []
    for k, (turn, t) in enumerate(turns["follower"], start=1):
        # A follower turn past the leader's count has nothing to agree with: wrong (summary.py: not agreed).
        other = lead[k - 1] if k <= len(lead) else "?"
        if k > len(lead) or turn != other:
            wrong.append({"index": k, "follower": turn, "leader": other, "t": _r(t)})
    follower_tiles, leader_tiles = tile_sequences(ep)
    same, divergence = tile_divergence(follower_tiles, leader_tiles)
    # "A route without intersections": the map has none; without a map layout, the leader met none.
    has = _map_has_intersections(ep)
    no_intersections = (not has) if has is not None else not (lead or any(x.leader_in_intersection
                                                                            for x in ep.truths))
    completed = (not no_intersections and len(lead) >= config.min_intersections and len(foll) >= len(lead)
                 and collisions == 0)
    return {
        "leader_intersections": len(lead), "follower_intersections": len(foll),
        "leader_turns": lead, "follower_turns": foll,
        "turns_agreed": sum(f == g for f, g in zip(foll, lead)),  # summary.py's turns_agreed
        "wrong_turns": wrong,
        "follower_tiles": [list(tile) for tile, _ in follower_tiles],
        "leader_tiles": [list(tile) for tile, _ in leader_tiles],
        "same_tiles": same, "tile_divergence": divergence,
        "completed": bool(completed), "no_intersections": bool(no_intersections),
        # the planner's own count of stop lines where it had no evidence of the leader's turn and took the default
        "guesses": max((s.guesses for s in ep.states if s.guesses is not None), default=None),  # None: not counted
    }


# --- safety and the lane ----------------------------------------------------------------------


def safety_metrics(ep: Episode, fr: Frames, config: MetricsConfig) -> dict:
    """Over every frame, warm-up included: a touch at the start is still a touch."""
    onsets = _onsets(fr.collision)
    hits = [{"t": _r(fr.t[i]), "what": fr.truths[i].collision_with or "?",
             "tile": list(fr.truths[i].tile) or None} for i in onsets]
    return {
        "collisions": int(len(onsets)), "collided_with": hits,
        "min_gap_m": _r(fr.gap.min()) if len(fr) else None,
        "closer_than_stop_s": _r(fr.dt[fr.gap < config.stop_distance_m].sum()),
        "off_road": int(len(_onsets(fr.off_road))),
        "off_road_s": _r(fr.dt[fr.off_road].sum()),
    }


def survival_s(fr: Frames) -> Optional[float]:
    """Sim time of the first collision or off-road onset; the episode's length if there was none."""
    if not len(fr):
        return None
    bad = np.flatnonzero(fr.collision | fr.off_road)
    return float(fr.t[bad[0]] if bad.size else fr.t[-1])


def lane_bounds(tile_size_m: float, config: MetricsConfig) -> tuple[float, float, float]:
    """Room for the robot's centre from the lane curve, in lane_offset_m's frame (+ left):
    (to the yellow line's inner edge, to the white line's inner edge, to the yellow line's middle)."""
    curve = config.lane_curve_frac * tile_size_m  # the curve's distance from the road's middle
    to_yellow = curve - config.yellow_line_m / 2
    to_white = tile_size_m / 2 - config.white_line_m - curve
    return to_yellow, to_white, curve


def lane_metrics(ep: Episode, fr: Frames, config: MetricsConfig) -> dict:
    survived = survival_s(fr)
    alive = fr.t <= survived if survived is not None else np.zeros(0, dtype=bool)
    heading = np.nan_to_num(fr.heading, nan=0.0)  # no lane pose: count the speed as along the lane
    distance = float((fr.speed * fr.dt * np.cos(heading))[alive].sum())
    # Lane keeping on the road only: off it, the offset to the nearest curve says nothing more than
    # safety's off_road_s already does (and would swamp the median's tail).
    on_lane = np.isfinite(fr.offset) & ~fr.off_road
    offset = fr.offset[on_lane]
    dt = fr.dt[on_lane]
    to_yellow, to_white, centre_line = lane_bounds(config.tile_size_m or ep.map.tile_size_m, config)
    half = config.robot_half_width_m
    # A wheel on or past a line's inner edge, where there are lines: an intersection tile has none inside
    # (only its stop lines), and the sim's lane curve there is one of several turns, not the one we drive.
    painted = ~fr.in_intersection[on_lane]
    over = ((offset + half > to_yellow) | (-offset + half > to_white)) & painted
    median_dev, p95_dev = _stats(np.abs(offset), config.percentile)
    return {
        "survival_s": _r(survived), "distance_m": _r(distance),
        "centre_deviation_median_m": median_dev, "centre_deviation_p95_m": p95_dev,
        "over_line_s": _r(dt[over].sum()),
        "oncoming_lane_s": _r(dt[offset > centre_line].sum()),  # the robot's centre past the yellow line's middle
    }


# --- following ----------------------------------------------------------------------------------


def lost_flags(ep: Episode, fr: Frames) -> np.ndarray:
    """Per truth frame: no tracker published a found Target for its seq (a missing Target is not found)."""
    names = tracker_names(ep)
    return np.array([not found_any(ep, names, int(s)) for s in fr.seq], dtype=bool)


NO_COMMAND = "(no command)"  # a truth frame no planner Command answered


def planner_states(ep: Episode, fr: Frames) -> list[str]:
    """Per truth frame: the planner's state as it answered that frame (the last PlannerState published before
    the frame's Command), ``NO_COMMAND`` where none answered it or no state had been published yet."""
    stamps = [s.wall_time for s in ep.states]
    out = []
    for seq in fr.seq:
        cmd = ep.commands.get(int(seq))
        k = bisect.bisect_right(stamps, cmd.wall_time) - 1 if cmd is not None else -1
        out.append(ep.states[k].state if k >= 0 else NO_COMMAND)
    return out


def out_of_band_by_state(ep: Episode, fr: Frames, scored: np.ndarray, error: np.ndarray,
                         config: MetricsConfig) -> dict[str, dict[str, float]]:
    """Where the time out of band went: for "nearer" and "farther", the share of the scored frames spent there
    in each planner state (the shares of both sides add up to 1 - in_band)."""
    states = [s for s, keep in zip(planner_states(ep, fr), scored) if keep]
    out: dict[str, dict[str, float]] = {}
    for side, flags in (("nearer", error < -config.gap_band_m), ("farther", error > config.gap_band_m)):
        counts: dict[str, int] = {}
        for state, off in zip(states, flags):
            if off:
                counts[state] = counts.get(state, 0) + 1
        out[side] = {state: _r(n / len(states)) for state, n in sorted(counts.items())}
    return out


def following_metrics(ep: Episode, fr: Frames, config: MetricsConfig) -> dict:
    """Gap and lost track after the warm-up. Gap error is the truth gap minus the target, frame-weighted
    (as summary.py's in-band share); lost time is dt-weighted."""
    scored = fr.t >= config.warmup_s
    error = fr.gap[scored] - config.gap_target_m
    in_band = np.abs(error) <= config.gap_band_m
    lost = lost_flags(ep, fr) & scored
    spans, reacquire = [], []
    for first, last in _runs(lost):
        # A span runs from its first lost frame to the frame the leader was found again (the last frame if never).
        end = last + 1 if last + 1 < len(fr) else last
        spans.append([_r(fr.t[first]), _r(fr.t[end])])
        if end != last:
            reacquire.append(float(fr.t[end] - fr.t[first]))
    return {
        "gap_error_mean_m": _r(error.mean()) if error.size else None,
        "gap_error_rmse_m": _r(np.sqrt(np.mean(error**2))) if error.size else None,
        "in_band": _r(in_band.mean()) if error.size else None,
        # Where the rest went: nearer than the band (a late stop) or farther (fallen behind)
        "below_band": _r((error < -config.gap_band_m).mean()) if error.size else None,
        "above_band": _r((error > config.gap_band_m).mean()) if error.size else None,
        "out_of_band_by_state": out_of_band_by_state(ep, fr, scored, error, config) if error.size else None,
        # Stop-and-go: the follower's stops against the leader's (each comes to rest once per stop)
        "follower_stops": _stops(fr.speed[scored]),
        "leader_stops": _stops(fr.leader_speed[scored]),
        "lost_s": _r(fr.dt[lost].sum()), "lost_spans": spans,
        "reacquire_mean_s": _r(np.mean(reacquire)) if reacquire else None,
        "reacquire_max_s": _r(max(reacquire)) if reacquire else None,
    }


# --- perception -------------------------------------------------------------------------------------


def tracker_metrics(ep: Episode, name: str, config: MetricsConfig) -> dict:
    """One tracker against the truth of the frames it answered. Errors over frames found while visible."""
    targets = ep.targets.get(name, {})
    pairs = [(truth, targets[truth.seq]) for truth in ep.truths if truth.seq in targets]
    visible = [(tr, tg) for tr, tg in pairs if tr.leader_visible]
    marker = [(tr, tg) for tr, tg in pairs if tr.marker_visible]
    hits = [(tr, tg) for tr, tg in visible if tg.found]
    p = config.percentile
    dist = _stats((abs(tg.distance_m - tr.leader_distance_m) for tr, tg in hits), p)
    bearing = _stats((_deg(tg.bearing_rad - tr.leader_bearing_rad) for tr, tg in hits), p)
    yaw = _stats((_deg(tg.yaw_rad - tr.leader_yaw_rad) for tr, tg in hits), p)
    return {
        "frames": len(pairs), "visible_frames": len(visible), "marker_visible_frames": len(marker),
        "detected_where_visible": _share(len(hits), len(visible)),
        "detected_where_marker_visible": _share(sum(tg.found for _, tg in marker), len(marker)),
        "false_detections": sum(tg.found and not tr.leader_visible for tr, tg in pairs),
        "distance_error_median_m": dist[0], "distance_error_p95_m": dist[1],
        "bearing_error_median_deg": bearing[0], "bearing_error_p95_deg": bearing[1],
        "yaw_error_median_deg": yaw[0], "yaw_error_p95_deg": yaw[1],
    }


def lane_estimate_metrics(ep: Episode, config: MetricsConfig) -> dict:
    """The lane detector against truth by tile kind, as benchmarks/lane_accuracy.py compares them: both
    offsets are + left of the right-lane curve and both headings + left of it, so the error is the plain
    difference (headings wrapped). Frames: on the road (a truth offset and not off_road, as lane_accuracy.py
    keeps on-road frames only) with an estimate."""
    groups: dict[str, list] = {kind: [] for kind in LANE_KINDS}
    for truth in ep.truths:
        est = ep.lanes.get(truth.seq)
        if est is not None and truth.lane_offset_m is not None and not truth.off_road:
            groups[kind_group(truth.tile_kind)].append((truth, est))
    out = {}
    for kind, pairs in groups.items():
        ok = [(tr, est) for tr, est in pairs if est.valid]
        off = _stats((abs(est.lateral_offset_m - tr.lane_offset_m) for tr, est in ok), config.percentile)
        head = _stats((_deg(est.heading_rad - (tr.lane_heading_rad or 0.0)) for tr, est in ok), config.percentile)
        out[kind] = {"frames": len(pairs), "valid": _share(len(ok), len(pairs)),
                     "offset_error_median_m": off[0], "offset_error_p95_m": off[1],
                     "heading_error_median_deg": head[0], "heading_error_p95_deg": head[1]}
    return out


def perception_metrics(ep: Episode, config: MetricsConfig) -> dict:
    return {"trackers": {name: tracker_metrics(ep, name, config) for name in tracker_names(ep)},
            "lane": lane_estimate_metrics(ep, config)}


# --- latency -------------------------------------------------------------------------------------------


def _stage(truths: list[schema.GroundTruth], answers: dict[int, schema.Stamped], p: float) -> tuple[dict, int]:
    """Publish-to-publish latency (the answer's wall_time minus its frame's truth wall_time) and the
    number of truth frames never answered."""
    ms = [1000.0 * (answers[t.seq].wall_time - t.wall_time) for t in truths if t.seq in answers]
    p50, p95 = _stats(ms, p)  # the median is the p50
    stats = {"n": len(ms), "p50_ms": p50, "p95_ms": p95, "max_ms": _r(max(ms)) if ms else None}
    return stats, sum(t.seq not in answers for t in truths)


def latency_metrics(ep: Episode, config: MetricsConfig) -> dict:
    answers = {"lane": ep.lanes}
    answers.update({f"target/{name}": ep.targets.get(name, {}) for name in tracker_names(ep)})
    answers["command"] = ep.commands  # the last Command answering each seq (episode.py keeps that one)
    stages, dropped = {}, {}
    for stage, table in answers.items():
        stages[f"frame->{stage}"], dropped[stage] = _stage(ep.truths, table, config.percentile)
    return {"stages": stages, "dropped": dropped, "frames": len(ep.truths), "frame_rate_hz": _frame_rate(ep.truths)}


def _frame_rate(truths: list) -> Optional[float]:
    """Frames the sim published per wall second: in the realtime clock, whether it kept its rate (a sim that
    renders slower than its rate runs slower than real time, and the pipeline sees a slower world)."""
    walls = [t.wall_time for t in truths if t.wall_time > 0]
    if len(walls) < 2 or walls[-1] <= walls[0]:
        return None
    return _r((len(walls) - 1) / (walls[-1] - walls[0]))


# --- one episode -------------------------------------------------------------------------------------------


def _header(ep: Episode) -> dict:
    """Who the episode was: the suite's spec first, the sim's summary and the recording next."""
    spec, summ = ep.spec, ep.summary
    clock = spec.get("clock") or ("lockstep" if ep.lockstep else "realtime")
    return {"id": str(spec.get("id") or ep.header.get("meta", {}).get("id") or ""),
            "map": str(spec.get("map") or summ.get("map_name") or ep.map.name),
            "seed": int(spec.get("seed", summ.get("seed", 0)) or 0),
            "route_name": str(spec.get("route") or summ.get("route") or ""),
            "clock": clock, "trackers": tracker_names(ep)}


def episode_metrics(ep: Episode, config: Optional[MetricsConfig] = None) -> dict:
    """metrics.json of one episode (the spec's layout; the route's name is "route_name", since "route"
    holds the route metrics)."""
    config = config or MetricsConfig()
    fr = Frames.of(ep)
    safety = safety_metrics(ep, fr, config)
    out = _header(ep)
    out.update(frames=len(fr), sim_time_s=_r(fr.t[-1]) if len(fr) else None,
               route=route_metrics(ep, safety["collisions"], config), safety=safety,
               lane=lane_metrics(ep, fr, config), following=following_metrics(ep, fr, config),
               perception=perception_metrics(ep, config), latency=latency_metrics(ep, config),
               undecodable=dict(ep.undecodable))
    return out


# --- time series for plots ---------------------------------------------------------------------------------------


def _gap_targets(ep: Episode, wall_times: np.ndarray) -> np.ndarray:
    """The planner's target gap in force at each frame's wall time; FOLLOW_GAP's before any state."""
    stamps = [s.wall_time for s in ep.states]
    out = np.full(len(wall_times), FOLLOW_GAP.target_m)
    for i, w in enumerate(wall_times):
        k = bisect.bisect_right(stamps, w) - 1
        if k >= 0 and ep.states[k].target_gap_m > 0:
            out[i] = ep.states[k].target_gap_m
    return out


def series(ep: Episode) -> dict[str, np.ndarray]:
    """Per truth frame arrays for plots (NaN where a tracker did not find the leader: a gap in the line).
    "lost" here covers every frame, warm-up included."""
    fr = Frames.of(ep)
    tr = ep.truths
    out = {
        "t": fr.t, "seq": fr.seq, "gap": fr.gap,
        "gap_target": _gap_targets(ep, np.array([x.wall_time for x in tr], dtype=float)),
        "lost": lost_flags(ep, fr),
        "true_distance": fr.gap,
        "true_bearing": np.array([x.leader_bearing_rad for x in tr], dtype=float),
        "true_yaw": np.array([x.leader_yaw_rad for x in tr], dtype=float),
        "leader_visible": np.array([x.leader_visible for x in tr], dtype=bool),
        "marker_visible": np.array([x.marker_visible for x in tr], dtype=bool),
        "collision": fr.collision, "off_road": fr.off_road,
        "follower_xy": np.array([[x.follower.x, x.follower.y] for x in tr], dtype=float).reshape(-1, 2),
        "leader_xy": np.array([[x.leader.x, x.leader.y] for x in tr], dtype=float).reshape(-1, 2),
        "lane_offset": fr.offset, "speed": fr.speed,
    }
    for name in tracker_names(ep):
        got = [ep.targets.get(name, {}).get(int(s)) for s in fr.seq]
        found = np.array([bool(g and g.found) for g in got], dtype=bool)
        out[f"found/{name}"] = found
        out[f"distance/{name}"] = np.array([g.distance_m if f else np.nan for g, f in zip(got, found)], dtype=float)
        out[f"bearing/{name}"] = np.array([g.bearing_rad if f else np.nan for g, f in zip(got, found)], dtype=float)
    return out


# --- a suite ---------------------------------------------------------------------------------------------------------


def _values(episodes: list[dict], group: str, key: str) -> list[float]:
    return [ep[group][key] for ep in episodes if ep.get(group, {}).get(key) is not None]


def _mean(values: list[float]) -> Optional[float]:
    return _r(sum(values) / len(values)) if values else None


def _pooled_latency(episodes: list[dict]) -> dict:
    """Per stage, the median over episodes of each episode's p50 and p95."""
    stages: dict[str, dict[str, list[float]]] = {}
    for ep in episodes:
        for stage, s in ep.get("latency", {}).get("stages", {}).items():
            pooled = stages.setdefault(stage, {"p50_ms": [], "p95_ms": []})
            for key in pooled:
                if s.get(key) is not None:
                    pooled[key].append(s[key])
    return {stage: {key: _r(median(v)) if v else None for key, v in pooled.items()}
            for stage, pooled in sorted(stages.items())}


def _dropped(episodes: list[dict]) -> dict[str, int]:
    """Frames no answer came for, per stage, over the episodes."""
    total: dict[str, int] = {}
    for ep in episodes:
        for stage, count in ((ep.get("latency") or {}).get("dropped") or {}).items():
            total[stage] = total.get(stage, 0) + int(count or 0)
    return dict(sorted(total.items()))


def suite_metrics(episodes: list[dict]) -> dict:
    """The suite's summary over episode metrics; an episode with "error" counts in errors and nowhere else
    (except its wall time)."""
    ok = [ep for ep in episodes if "error" not in ep]
    routes = [ep["route"] for ep in ok if isinstance(ep.get("route"), dict)]
    deviations = _values(ok, "lane", "centre_deviation_median_m")
    return {
        "episodes": len(episodes), "errors": len(episodes) - len(ok),
        "completed": sum(bool(r.get("completed")) for r in routes),
        "with_route": sum(not r.get("no_intersections", True) for r in routes),
        "turns_agreed": sum(r.get("turns_agreed", 0) for r in routes),
        "leader_turns": sum(len(r.get("leader_turns", [])) for r in routes),
        "same_tiles": sum(bool(r.get("same_tiles")) for r in routes),
        "guesses": (sum(r["guesses"] for r in routes if r.get("guesses") is not None)
                    if any(r.get("guesses") is not None for r in routes) else None),
        "collisions": sum(_values(ok, "safety", "collisions")),
        "off_road": sum(_values(ok, "safety", "off_road")),
        "in_band_mean": _mean(_values(ok, "following", "in_band")),
        "below_band_mean": _mean(_values(ok, "following", "below_band")),
        "above_band_mean": _mean(_values(ok, "following", "above_band")),
        "follower_stops_total": sum(_values(ok, "following", "follower_stops")),
        "leader_stops_total": sum(_values(ok, "following", "leader_stops")),
        "follower_intersections_total": sum(r.get("follower_intersections", 0) for r in routes),
        "gap_rmse_mean_m": _mean(_values(ok, "following", "gap_error_rmse_m")),
        "lost_s_total": _r(sum(_values(ok, "following", "lost_s"))),
        "survival_s_total": _r(sum(_values(ok, "lane", "survival_s"))),
        "distance_m_total": _r(sum(_values(ok, "lane", "distance_m"))),
        "centre_deviation_median_m": _r(median(deviations)) if deviations else None,
        "sim_time_s_total": _r(sum(ep.get("sim_time_s") or 0.0 for ep in ok)),
        "over_line_s_total": _r(sum(_values(ok, "lane", "over_line_s"))),
        "oncoming_lane_s_total": _r(sum(_values(ok, "lane", "oncoming_lane_s"))),
        "frames_total": sum(int((ep.get("latency") or {}).get("frames") or 0) for ep in ok),
        "dropped_total": _dropped(ok),
        "frame_rate_hz_median": _r(median(rates)) if (rates := _values(ok, "latency", "frame_rate_hz")) else None,
        "latency": _pooled_latency(ok),
        "wall_s_total": _r(sum(ep.get("wall_s") or 0.0 for ep in episodes)),
    }
