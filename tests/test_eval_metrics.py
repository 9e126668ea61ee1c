"""tools/eval/metrics.py on small synthetic episodes whose metrics are computed by hand.

Frames are 0.25 s apart (exact in binary), so frames 0..3 are the 1 s warm-up and
every "seconds with X" is a multiple of 0.25.
"""

from __future__ import annotations

import json
import math

import msgpack
import msgspec
import pytest

from services.sim.summary import EpisodeSummary
from shared import keys, schema
from shared.geometry import wrap_angle
from shared.recording import RecordingWriter
from tools.eval import episode as episode_mod
from tools.eval.episode import Episode, MapLayout, add_message
from tools.eval.metrics import MetricsConfig, episode_metrics, lane_bounds, series, suite_metrics

DT = 0.25
WALL0 = 1000.0
Y = -0.1  # every robot drives along row j = 0


def truth(seq: int, **kw) -> schema.GroundTruth:
    """A frame of truth: the follower at x = 0.3 + 0.05 seq, the leader 0.5 m ahead, all nominal unless told."""
    fx = kw.pop("fx", 0.3 + 0.05 * seq)
    lx = kw.pop("lx", fx + 0.5)
    fields = dict(seq=seq, stamp=seq * DT, wall_time=WALL0 + seq * DT,
                  follower=schema.Pose2D(x=fx, y=Y, theta=0.0), leader=schema.Pose2D(x=lx, y=Y, theta=0.0),
                  leader_distance_m=0.45, leader_bearing_rad=0.0, leader_yaw_rad=0.0, leader_visible=True,
                  marker_visible=True, lane_offset_m=0.0, lane_heading_rad=0.0,
                  tile=list(MapLayout().tile_of(fx, Y)), tile_kind="straight", follower_speed_mps=0.2)
    fields.update(kw)
    return schema.GroundTruth(**fields)


def target(seq: int, tracker: str = "aruco", found: bool = True, latency_s: float = 0.02, **kw) -> schema.Target:
    return schema.Target(seq=seq, stamp=seq * DT, wall_time=WALL0 + seq * DT + latency_s, tracker=tracker,
                         found=found, **kw)


def lane(seq: int, latency_s: float = 0.01, valid: bool = True, **kw) -> schema.LaneEstimate:
    return schema.LaneEstimate(seq=seq, stamp=seq * DT, wall_time=WALL0 + seq * DT + latency_s, valid=valid, **kw)


def command(seq: int, latency_s: float = 0.03) -> schema.Command:
    return schema.Command(seq=seq, stamp=seq * DT, wall_time=WALL0 + seq * DT + latency_s, linear_mps=0.2,
                          angular_radps=0.0, source="planner")


def leave(robot: str, turn: str) -> schema.IntersectionEvent:
    return schema.IntersectionEvent(robot=robot, kind="leave", tile=[1, 0], turn=turn)


def build(messages) -> Episode:
    ep = Episode()
    for msg in messages:
        add_message(ep, msg)
    ep.truths.sort(key=lambda t: t.seq)
    return ep


def nominal(n: int, **truth_kw) -> list:
    """n frames of truth with a found aruco target, a lane estimate and a command each."""
    out = []
    for s in range(n):
        out += [truth(s, **truth_kw), target(s), lane(s), command(s)]
    return out


# --- route ---------------------------------------------------------------------------------------------


LEADER_TURNS = ["RIGHT", "LEFT", "STRAIGHT", "RIGHT"]
FOLLOWER_TURNS = ["RIGHT", "STRAIGHT", "STRAIGHT", "RIGHT"]  # the 2nd is wrong


def route_episode(collision_frames=()) -> list[schema.GroundTruth]:
    """12 frames: the leader leaves intersections at frames 1, 3, 5, 7, the follower one frame later each."""
    truths = []
    for s in range(12):
        events = []
        if s in (1, 3, 5, 7):
            events.append(leave("leader", LEADER_TURNS[(s - 1) // 2]))
        if s in (2, 4, 6, 8):
            events.append(leave("follower", FOLLOWER_TURNS[(s - 2) // 2]))
        touching = s in collision_frames
        truths.append(truth(s, events=events, collision=touching,
                            collision_with="barrier at (1.60, -3.07)" if touching else ""))
    return truths


def test_a_wrong_turn_is_listed_and_a_collision_spoils_completion():
    m = episode_metrics(build(route_episode(collision_frames=(9, 10, 11))))
    r = m["route"]
    assert r["leader_turns"] == LEADER_TURNS and r["follower_turns"] == FOLLOWER_TURNS
    assert (r["leader_intersections"], r["follower_intersections"], r["turns_agreed"]) == (4, 4, 3)
    assert r["wrong_turns"] == [{"index": 2, "follower": "STRAIGHT", "leader": "LEFT", "t": 4 * DT}]
    assert r["no_intersections"] is False
    assert r["completed"] is False  # 4 intersections, caught up, but it touched a barrier
    s = m["safety"]
    assert s["collisions"] == 1  # three touching frames, one onset
    assert s["collided_with"] == [{"t": 9 * DT, "what": "barrier at (1.60, -3.07)", "tile": [1, 0]}]
    assert m["lane"]["survival_s"] == 9 * DT


def test_the_planners_guesses_at_the_line_are_counted_from_its_last_state():
    states = [schema.PlannerState(seq=s, stamp=s * DT, state="MOVING_IN_LANE", guesses=g)
              for s, g in ((2, 0), (5, 1), (9, 1))]
    assert episode_metrics(build(route_episode() + states))["route"]["guesses"] == 1
    assert episode_metrics(build(route_episode()))["route"]["guesses"] is None  # no states: not known
    older = [schema.PlannerState(seq=2, stamp=2 * DT, state="MOVING_IN_LANE")]  # a planner that did not count
    assert episode_metrics(build(route_episode() + older))["route"]["guesses"] is None


def test_completion_needs_enough_intersections_and_the_follower_caught_up():
    assert episode_metrics(build(route_episode()))["route"]["completed"] is True  # wrong turns do not spoil it
    assert episode_metrics(build(route_episode()), MetricsConfig(min_intersections=5))["route"]["completed"] is False
    behind = [t for t in route_episode() if t.seq != 8]  # the follower's 4th leave is never seen
    assert episode_metrics(build(behind))["route"]["completed"] is False


def test_our_turns_and_gap_band_agree_with_the_sims_summary():
    truths = route_episode(collision_frames=(9, 10, 11))
    for t, gap in zip(truths, [0.45, 0.7, 0.3, 0.5, 0.2, 0.45, 0.51, 0.6, 0.38, 0.9, 0.45, 0.3]):
        t.leader_distance_m = gap
    summary = EpisodeSummary()
    for t in truths:
        summary.add(t)
    m = episode_metrics(build(truths))
    assert m["route"]["turns_agreed"] == summary.turns_agreed
    assert m["route"]["leader_turns"] == summary.leader_turns
    assert m["safety"]["collisions"] == summary.collisions
    assert m["following"]["in_band"] == round(summary.gap_in_band, 4)


def test_a_map_without_intersections_is_never_completed():
    ep = build(nominal(8))
    ep.map = MapLayout(tiles=[{"i": 0, "j": 0, "kind": "straight/E", "drivable": True},
                              {"i": 1, "j": 0, "kind": "curve_left/N", "drivable": True}])
    r = episode_metrics(ep)["route"]
    assert (r["no_intersections"], r["completed"]) == (True, False)
    ep.map.tiles.append({"i": 2, "j": 0, "kind": "4way", "drivable": True})
    assert episode_metrics(ep)["route"]["no_intersections"] is False


def test_a_trailing_follower_drives_the_leaders_tiles():
    r = episode_metrics(build(nominal(24)))["route"]
    # follower x 0.30..1.45 -> tiles 0, 1, 2; the leader 0.5 m ahead: 1, 2, 3 (tile 0.585 m)
    assert r["follower_tiles"] == [[0, 0], [1, 0], [2, 0]]
    assert r["leader_tiles"] == [[1, 0], [2, 0], [3, 0]]
    assert (r["same_tiles"], r["tile_divergence"]) == (True, None)


def test_a_follower_leaving_the_leaders_tiles_is_caught_where_it_diverged():
    # The leader goes on east along row 0; the follower turns south into (1, 1) at frame 6.
    truths = [truth(s, tile=[0, 0] if s < 3 else [1, 0] if s < 6 else [1, 1], lx=0.7 + 0.1 * s) for s in range(10)]
    r = episode_metrics(build(truths))["route"]
    assert r["leader_tiles"] == [[1, 0], [2, 0]]
    assert r["same_tiles"] is False
    assert r["tile_divergence"] == {"index": 1, "follower": [1, 1], "leader": [2, 0], "t": 6 * DT}
    never = [truth(s, tile=[0, 5], lx=0.7) for s in range(4)]  # never reached the leader's first tile
    r = episode_metrics(build(never))["route"]
    assert (r["same_tiles"], r["tile_divergence"]) == (False, None)


# --- safety and the lane --------------------------------------------------------------------------------


def test_lane_geometry_time_over_lines_distance_and_survival():
    to_yellow, to_white, centre = lane_bounds(0.585, MetricsConfig())
    assert (round(to_yellow, 4), round(to_white, 4), round(centre, 4)) == (0.1045, 0.1275, 0.117)
    # Offsets + left. Over a line: > 0.1045 - 0.065 = 0.0395 (yellow) or < -(0.1275 - 0.065) = -0.0625 (white).
    offsets = [0.0, 0.01, -0.02, 0.05, -0.05, -0.07, 0.13, None, 0.2, 0.0]  # frame 8: off the road, not scored
    gaps = [0.45, 0.45, 0.45, 0.2, 0.24, 0.45, 0.45, 0.45, 0.1, 0.45]
    truths = [truth(s, lane_offset_m=o, lane_heading_rad=None if o is None else (math.pi / 3 if s == 2 else 0.0),
                    leader_distance_m=g, off_road=s in (7, 8), tile_kind="" if o is None else "straight")
              for s, (o, g) in enumerate(zip(offsets, gaps))]
    m = episode_metrics(build(truths))
    lane_m, safety = m["lane"], m["safety"]
    assert lane_m["over_line_s"] == 3 * DT  # frames 3 (yellow), 5 (white), 6 (yellow)
    # inside an intersection there are no lines to be over
    crossing = [msgspec.structs.replace(t, follower_in_intersection=t.seq in (3, 5), tile_kind="4way")
                if t.seq in (3, 5) else t for t in truths]
    assert episode_metrics(build(crossing))["lane"]["over_line_s"] == DT  # frame 6 only
    assert lane_m["oncoming_lane_s"] == DT  # frame 6: its centre past the yellow line's middle (0.117)
    assert lane_m["centre_deviation_median_m"] == (0.02 + 0.05) / 2  # 0, 0, .01, .02, .05, .05, .07, .13
    assert lane_m["survival_s"] == 7 * DT  # off the road at frame 7
    # 0.2 m/s over frames 1..7 (frame 0 has dt 0), frame 2 at 60 degrees to the lane counts half
    assert lane_m["distance_m"] == pytest.approx(0.2 * DT * 6 + 0.2 * DT * 0.5, abs=1e-4)
    assert (safety["off_road"], safety["off_road_s"]) == (1, 2 * DT)
    assert safety["min_gap_m"] == 0.1
    assert safety["closer_than_stop_s"] == 3 * DT  # frames 3, 4, 8 below 0.25 m
    assert safety["collisions"] == 0 and safety["collided_with"] == []


# --- following -------------------------------------------------------------------------------------------


def test_gap_error_and_band_skip_the_warm_up():
    gaps = [5.0, 5.0, 5.0, 5.0, 0.45, 0.50, 0.40, 0.60, 0.28]  # frames 0..3: the warm-up, not scored
    m = episode_metrics(build(truth(s, leader_distance_m=g) for s, g in enumerate(gaps)))["following"]
    errors = [0.0, 0.05, -0.05, 0.15, -0.17]
    assert m["gap_error_mean_m"] == round(sum(errors) / 5, 4) == -0.004
    assert m["gap_error_rmse_m"] == round(math.sqrt(sum(e * e for e in errors) / 5), 4) == 0.1062
    assert m["in_band"] == 0.6
    assert (m["below_band"], m["above_band"]) == (0.2, 0.2)  # 0.28 m nearer, 0.60 m farther


def planner_state(wall_time: float, state: str) -> schema.PlannerState:
    return schema.PlannerState(seq=0, stamp=0.0, wall_time=wall_time, state=state)


def test_the_time_out_of_band_is_split_by_the_planners_state_as_it_answered_each_frame():
    gaps = [5.0, 5.0, 5.0, 5.0, 0.45, 0.60, 0.62, 0.30, 0.70, 0.45]  # frames 4..9 scored
    msgs = [truth(s, leader_distance_m=g) for s, g in enumerate(gaps)]
    msgs += [command(s) for s in range(9)]  # frame 9: no command answered it
    # FOLLOWING from the start; WAITING_AT_STOP_LINE published after frame 5's command, before frame 6's
    msgs += [planner_state(WALL0 - 1.0, "FOLLOWING"), planner_state(WALL0 + 5 * DT + 0.1, "WAITING_AT_STOP_LINE")]
    m = episode_metrics(build(msgs))["following"]
    assert m["out_of_band_by_state"] == {
        "nearer": {"WAITING_AT_STOP_LINE": round(1 / 6, 4)},  # frame 7
        "farther": {"FOLLOWING": round(1 / 6, 4), "WAITING_AT_STOP_LINE": round(2 / 6, 4)},  # 5; 6 and 8
    }
    shares = [v for side in m["out_of_band_by_state"].values() for v in side.values()]
    assert sum(shares) == pytest.approx(1 - m["in_band"], abs=1e-3)
    late = [truth(s, leader_distance_m=0.7) for s in range(6)] + [command(s) for s in range(6)]
    assert episode_metrics(build(late))["following"]["out_of_band_by_state"]["farther"] == {"(no command)": 1.0}


def test_stops_are_counted_once_each_with_hysteresis():
    # The follower stops twice (a crawl flickering about 0.01 m/s is still the first stop); the leader once.
    follower = [0.2, 0.2, 0.2, 0.2, 0.2, 0.0, 0.012, 0.008, 0.03, 0.2, 0.2, 0.0, 0.0]
    leader = [0.2] * 7 + [0.0, 0.0] + [0.2] * 4
    m = episode_metrics(build(truth(s, follower_speed_mps=f, leader_speed_mps=g)
                              for s, (f, g) in enumerate(zip(follower, leader))))["following"]
    assert (m["follower_stops"], m["leader_stops"]) == (2, 1)


def test_lost_spans_and_reacquire_times_are_exact():
    msgs = []
    for s in range(20):
        msgs.append(truth(s))
        if s != 12:  # frame 12: neither tracker answered at all (counts as not found, and as dropped)
            msgs.append(target(s, "aruco", found=s not in (0, 1, 6, 7, 8, 9) and s < 16))
            msgs.append(target(s, "dolo", found=False))
    m = episode_metrics(build(msgs))
    f = m["following"]
    # Lost after the warm-up: 6..9, 12, 16..19 (frames 0, 1 are in the warm-up)
    assert f["lost_s"] == 9 * DT
    assert f["lost_spans"] == [[6 * DT, 10 * DT], [12 * DT, 13 * DT], [16 * DT, 19 * DT]]
    assert f["reacquire_mean_s"] == (1.0 + 0.25) / 2  # the last span never ended: not a reacquisition
    assert f["reacquire_max_s"] == 1.0
    assert m["latency"]["dropped"] == {"lane": 20, "target/aruco": 1, "target/dolo": 1, "command": 20}
    assert series(build(msgs))["lost"].tolist()[:3] == [True, True, False]  # the plot's series keeps the warm-up


def test_no_loss_means_no_reacquire_values():
    f = episode_metrics(build(nominal(8)))["following"]
    assert (f["lost_s"], f["lost_spans"], f["reacquire_mean_s"], f["reacquire_max_s"]) == (0.0, [], None, None)


# --- perception -------------------------------------------------------------------------------------------


def test_tracker_errors_detection_rates_and_false_detections():
    msgs = []
    for s in range(10):
        bearing, yaw = 0.1 * math.sin(s), (math.pi - 0.02 if s % 2 else 0.3)  # odd frames: yaw error wraps
        visible = s != 9
        msgs.append(truth(s, leader_distance_m=0.4 + 0.01 * s, leader_bearing_rad=bearing, leader_yaw_rad=yaw,
                          leader_visible=visible, marker_visible=s < 6))
        found = s != 3  # missed once while visible; found at frame 9 where nothing is visible
        msgs.append(target(s, found=found, distance_m=0.42 + 0.01 * s, bearing_rad=bearing + 0.01,
                           yaw_rad=wrap_angle(yaw + 0.05)))
    t = episode_metrics(build(msgs))["perception"]["trackers"]["aruco"]
    assert (t["frames"], t["visible_frames"], t["marker_visible_frames"]) == (10, 9, 6)
    assert t["detected_where_visible"] == round(8 / 9, 4)
    assert t["detected_where_marker_visible"] == round(5 / 6, 4)
    assert t["false_detections"] == 1
    assert t["distance_error_median_m"] == 0.02 and t["distance_error_p95_m"] == 0.02
    assert t["bearing_error_median_deg"] == round(math.degrees(0.01), 4)
    assert t["yaw_error_median_deg"] == t["yaw_error_p95_deg"] == round(math.degrees(0.05), 4)  # not 360 - 2.9


def test_lane_errors_by_tile_kind_use_the_same_signs_as_truth():
    msgs = []
    plan = [("straight", 0.05, 0.06, True), ("straight", -0.02, -0.01, True), ("curve_left", 0.03, 0.0, True),
            ("curve_right", 0.0, 0.0, False), ("4way", 0.01, 0.06, True), ("3way_left", 0.0, 0.05, True)]
    for s, (kind, offset, estimate, valid) in enumerate(plan):
        msgs.append(truth(s, tile_kind=kind, lane_offset_m=offset, lane_heading_rad=0.1))
        msgs.append(lane(s, valid=valid, lateral_offset_m=estimate, heading_rad=0.1 + math.radians(2)))
    msgs.append(truth(6, tile_kind="asphalt", lane_offset_m=None, lane_heading_rad=None))  # off road: not scored
    msgs.append(lane(6, valid=False, status="off_road"))
    msgs.append(truth(7, tile_kind="straight", lane_offset_m=0.3, lane_heading_rad=0.0, off_road=True))  # neither
    msgs.append(lane(7, lateral_offset_m=0.0))
    by_kind = episode_metrics(build(msgs))["perception"]["lane"]
    assert set(by_kind) == {"straight", "curve", "intersection", "other"}
    assert by_kind["straight"]["frames"] == 2 and by_kind["straight"]["valid"] == 1.0
    assert by_kind["straight"]["offset_error_median_m"] == 0.01  # +0.05 truth, +0.06 estimate: same sign
    assert by_kind["curve"]["frames"] == 2 and by_kind["curve"]["valid"] == 0.5
    assert by_kind["curve"]["offset_error_median_m"] == 0.03
    assert by_kind["intersection"]["offset_error_median_m"] == 0.05
    assert by_kind["intersection"]["heading_error_median_deg"] == 2.0
    assert by_kind["other"] == {"frames": 0, "valid": None, "offset_error_median_m": None,
                                "offset_error_p95_m": None, "heading_error_median_deg": None,
                                "heading_error_p95_deg": None}


# --- latency -------------------------------------------------------------------------------------------------


def test_latency_percentiles_from_wall_times_and_a_dropped_frame():
    msgs = []
    for s, ms in enumerate([10, 20, 30, 40]):
        msgs += [truth(s), lane(s, latency_s=ms / 1000), command(s, latency_s=2 * ms / 1000)]
    msgs.append(truth(4))  # no answer ever came for frame 4
    lat = episode_metrics(build(msgs))["latency"]
    assert lat["frames"] == 5
    assert lat["stages"]["frame->lane"] == {"n": 4, "p50_ms": 25.0, "p95_ms": 38.5, "max_ms": 40.0}
    assert lat["stages"]["frame->command"] == {"n": 4, "p50_ms": 50.0, "p95_ms": 77.0, "max_ms": 80.0}
    assert lat["dropped"] == {"lane": 1, "command": 1}
    assert lat["frame_rate_hz"] == 1 / DT  # five frames DT apart in wall time


def test_a_sim_slower_than_its_rate_shows_in_the_frame_rate():
    slow = [truth(s, wall_time=WALL0 + 2 * s * DT) for s in range(5)]  # each frame took twice its sim time
    assert episode_metrics(build(slow))["latency"]["frame_rate_hz"] == 0.5 / DT


# --- the whole dict, a recording, series, a suite ----------------------------------------------------------------


def test_an_empty_episode_gives_nulls_not_nans():
    m = episode_metrics(Episode())
    json.dumps(m, allow_nan=False)
    assert m["frames"] == 0 and m["sim_time_s"] is None
    assert m["safety"]["min_gap_m"] is None and m["lane"]["survival_s"] is None
    assert m["following"]["gap_error_rmse_m"] is None and m["following"]["in_band"] is None
    assert m["latency"]["stages"]["frame->lane"]["p50_ms"] is None and m["latency"]["frame_rate_hz"] is None


def test_round_trip_through_a_recording_file_counts_the_undecodable(tmp_path):
    folder = tmp_path / "ep1"
    msgs = nominal(6) + [schema.PlannerState(seq=2, stamp=0.5, wall_time=WALL0 + 0.51, state="FOLLOWING",
                                             target_gap_m=0.5)]
    with RecordingWriter(folder / episode_mod.RECORDING) as rec:
        for msg in msgs:
            topic = next(t for t in keys.TOPICS if isinstance(msg, t.type))
            key = topic.key(tracker=getattr(msg, "tracker", "*"))
            rec.write(key, schema.encode(msg), t=getattr(msg, "wall_time", WALL0) + 0.001)
        rec.write(keys.LANE.key(), msgpack.packb({"seq": 1, "valid": "maybe"}), t=WALL0)  # fails validation
        rec.write(keys.LANE.key(), b"\xc1 not msgpack", t=WALL0)
        rec.write("duckiefollow/follower/nowhere", b"", t=WALL0)  # no topic for this key
    (folder / episode_mod.SUMMARY).write_text(json.dumps({"map": {"name": "loop", "tile_size_m": 0.585}}))
    (folder / episode_mod.SPEC).write_text(json.dumps({"id": "loop-s1", "map": "loop", "seed": 1, "route": "LSR",
                                                       "trackers": ["aruco", "dolo"]}))
    ep = episode_mod.load(folder)
    m = episode_metrics(ep)
    json.dumps(m, allow_nan=False)
    assert m["undecodable"] == {keys.LANE.key(): 2, "duckiefollow/follower/nowhere": 1}
    assert (m["id"], m["map"], m["seed"], m["route_name"], m["clock"]) == ("loop-s1", "loop", 1, "LSR", "realtime")
    assert m["trackers"] == ["aruco", "dolo"]  # dolo named by the spec, silent: dropped every frame
    assert m["frames"] == 6 and m["sim_time_s"] == 5 * DT
    assert m["latency"]["dropped"] == {"lane": 0, "target/aruco": 0, "target/dolo": 6, "command": 0}
    assert m["latency"]["stages"]["frame->target/aruco"]["p50_ms"] == 20.0
    assert m["perception"]["trackers"]["dolo"]["frames"] == 0
    assert m["perception"]["trackers"]["aruco"]["false_detections"] == 0
    assert m["perception"]["trackers"]["aruco"]["detected_where_visible"] == 1.0
    in_memory = episode_metrics(build(msgs))
    assert m["following"] == in_memory["following"] and m["route"] == in_memory["route"]
    s = series(ep)
    # The planner's target from the first frame after its state was published (frame 2's, 10 ms after it)
    assert s["gap_target"].tolist() == [0.45, 0.45, 0.45, 0.5, 0.5, 0.5]


def test_series_has_one_row_per_truth_frame():
    msgs = nominal(5)
    msgs[1 + 4 * 2] = target(2, found=False)  # frame 2: aruco did not find the leader
    s = series(build(msgs))
    assert s["t"].tolist() == [0.0, 0.25, 0.5, 0.75, 1.0] and s["seq"].tolist() == [0, 1, 2, 3, 4]
    assert s["follower_xy"].shape == (5, 2) and s["leader_xy"][0].tolist() == [0.8, Y]
    assert s["found/aruco"].tolist() == [True, True, False, True, True]
    assert math.isnan(s["distance/aruco"][2]) and s["distance/aruco"][0] == 0.0
    for name in ("gap", "gap_target", "lost", "true_distance", "true_bearing", "true_yaw", "leader_visible",
                 "marker_visible", "collision", "off_road", "bearing/aruco"):
        assert len(s[name]) == 5, name


def test_suite_metrics_pool_episodes_and_count_errors():
    a = episode_metrics(build(route_episode()))  # completed, 3 of 4 turns agreed
    b = episode_metrics(build(route_episode(collision_frames=(9, 10, 11))))
    a["wall_s"], b["wall_s"] = 10.0, 20.0
    a["latency"]["stages"]["frame->lane"].update(p50_ms=10.0, p95_ms=30.0)
    b["latency"]["stages"]["frame->lane"].update(p50_ms=20.0, p95_ms=50.0)
    a["following"]["in_band"], b["following"]["in_band"] = 0.8, 0.5
    a["lane"]["centre_deviation_median_m"], b["lane"]["centre_deviation_median_m"] = 0.01, 0.03
    failed = {"id": "x", "map": "loop", "seed": 3, "error": "sim did not start", "wall_s": 5.0}
    s = suite_metrics([a, b, failed])
    assert (s["episodes"], s["errors"], s["completed"], s["with_route"]) == (3, 1, 1, 2)
    assert (s["turns_agreed"], s["leader_turns"], s["same_tiles"]) == (6, 8, 2)
    assert (s["collisions"], s["off_road"]) == (1, 0)
    assert s["in_band_mean"] == 0.65 and s["centre_deviation_median_m"] == 0.02
    assert s["latency"]["frame->lane"] == {"p50_ms": 15.0, "p95_ms": 40.0}
    assert s["survival_s_total"] == 11 * DT + 9 * DT  # a's whole length, b's first collision
    assert s["wall_s_total"] == 35.0
    a["lane"]["over_line_s"], b["lane"]["over_line_s"] = 0.5, 1.5
    a["latency"]["dropped"], b["latency"]["dropped"] = {"lane": 2, "command": 0}, {"lane": 1, "command": 4}
    s = suite_metrics([a, b, failed])
    assert s["over_line_s_total"] == 2.0 and s["sim_time_s_total"] == round(a["sim_time_s"] + b["sim_time_s"], 4)
    assert s["dropped_total"] == {"command": 4, "lane": 3}
    assert suite_metrics([a, b, failed])["guesses"] is None  # neither counted
    a["route"]["guesses"], b["route"]["guesses"] = 1, None
    assert suite_metrics([a, b, failed])["guesses"] == 1
    assert s["frames_total"] == a["latency"]["frames"] + b["latency"]["frames"] > 0
    json.dumps(s, allow_nan=False)
