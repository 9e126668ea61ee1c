"""The planner core in the loop with a scripted kinematic world (tests/planner_scenario.py).

Not the sim: a check that the pieces add up to following a leader through
intersections, curves and a tracker swap, measured the way the benchmark will
measure it (turn agreement, collisions, gap in band, lateral error).
"""

from __future__ import annotations

import math
import statistics

import pytest

from services.planner import params as planner_params
from services.planner.core import Planner
from tests import planner_scenario as sc

ROUTE = [("straight", 0.9), ("intersection", "LEFT"), ("straight", 0.6), ("curve", "RIGHT"), ("straight", 0.6),
         ("intersection", "STRAIGHT"), ("straight", 0.6), ("intersection", "RIGHT"), ("straight", 0.6),
         ("curve", "LEFT"), ("straight", 0.6), ("intersection", "LEFT"), ("straight", 0.9)]


def drive(pieces, seconds, policy="prefer=aruco", trackers=("aruco",), seed=0, leader_speed=0.2, hook=None,
          leader_pauses=(), sets=(), **world_args):
    world = sc.World(sc.build_road(pieces), seed=seed, trackers=trackers, leader_speed=leader_speed,
                     leader_pauses=leader_pauses, **world_args)
    planner = Planner(planner_params.load(sets=sets), policy, camera_forward_m=sc.CAMERA_FORWARD)
    log = []
    for i in range(int(seconds * 30)):
        if hook:
            hook(i, world, planner)
        frame = world.observe()
        cmd, state = planner.step(frame.lane, frame.targets)
        s, lateral, _ = world.follower_s()
        leader_driving = world.s_leader < world.road.s[-1]  # not yet at the road's end, where it stops for good
        log.append((state.state, state.reason, state.tracker, cmd.linear_mps, lateral, world.gaps[-1], leader_driving))
        world.apply(cmd)
    return world, planner, log


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_follows_through_four_intersections_taking_the_leaders_turns(seed):
    world, planner, log = drive(ROUTE, 45.0, seed=seed)
    leader_turns = [a for kind, a in ROUTE if kind == "intersection"]
    assert planner.crossing.turns == leader_turns
    assert planner.detector.decisions == leader_turns  # from the leader, not from the default
    assert not world.collided
    lateral = [abs(entry[4]) for entry in log]
    assert max(lateral) < 0.12  # the lane is 0.29 m wide from the centre line to the edge
    # While the leader drives: once it has stopped at the road's end for good, where the follower comes to
    # rest decides the rest of the run (0.349 or 0.351 m flips the whole tail across the band's edge).
    moving = [entry[5] for entry in log[30:] if entry[0] != "STOPPED" and entry[6]]
    in_band = sum(abs(g - 0.45) <= 0.10 for g in moving) / len(moving)
    assert in_band >= 0.85, f"gap in band {in_band:.0%}, median {statistics.median(moving):.2f} m"
    assert not any(entry[0] == "STOPPED" for entry in log[15:]), "never stopped once under way"


def test_tracker_killed_mid_run_is_replaced_without_a_stop():
    def hook(i, world, planner):
        if i == 0:
            planner.set_tracker_alive("aruco", True)
            planner.set_tracker_alive("aruco_b", True)
        if i == 150:  # the one in use dies: its token goes, its messages stop
            planner.set_tracker_alive("aruco", False)
            world.trackers.remove("aruco")

    world, planner, log = drive(ROUTE[:3], 12.0, policy="prefer=aruco,aruco_b", trackers=("aruco", "aruco_b"),
                                hook=hook)
    assert {entry[2] for entry in log[20:150]} == {"aruco"}
    assert {entry[2] for entry in log[151:]} == {"aruco_b"}
    assert all(entry[3] > 0 for entry in log[140:200])
    assert planner.crossing.turns == ["LEFT"]


def test_fuse_follows_like_prefer():
    world, planner, log = drive(ROUTE[:5], 16.0, policy="fuse", trackers=("aruco", "dolo"))
    assert planner.crossing.turns == ["LEFT"] and not world.collided
    assert any(entry[2] == "aruco+dolo" for entry in log)


def test_leader_that_stops_dead_stops_the_follower_short_of_it():
    world, planner, log = drive([("straight", 4.0)], 10.0, leader_speed=lambda t: 0.2 if t < 3.0 else 0.0)
    assert not world.collided
    assert min(world.gaps) > 0.2
    assert log[-1][3] == 0.0
    assert log[-1][0] in ("STOPPED", "FOLLOWING")


def test_a_leader_braking_dead_from_speed_leaves_the_follower_in_the_band():
    # The gap controller's closing rate comes a few frames late (the filter), and the robot rolls on for its
    # dead time and speed lag: from 0.28 m/s (the realistic leader's +40 %) it came to rest at 0.33 m, below
    # the band. The stopping envelope (gap.standstill_m, gap.stop_time_s) keeps it at 0.35 or more.
    world, planner, log = drive([("straight", 4.0)], 10.0, leader_speed=lambda t: 0.28 if t < 3.0 else 0.0)
    assert not world.collided and log[-1][3] == 0.0
    assert min(world.gaps) >= 0.35, f"came to rest {min(world.gaps):.3f} m behind"


def test_a_leader_standing_when_it_goes_out_of_view_is_not_driven_into():
    # udem1 seed 11 (realistic suite): stopped 0.28 m behind a leader standing side on in a bend, ArUco lost its
    # marker; the follower drove on at cruise and stopped "too close" at 0.18 m. Here the tracker goes blind
    # for 2 s with the leader standing: the follower stays put; when the leader drives off it follows again.
    def hook(i, world, planner):
        world.fov = 0.0 if 150 <= i < 210 else math.radians(80)

    world, planner, log = drive([("straight", 4.0)], 12.0, hook=hook,
                                leader_speed=lambda t: 0.2 if t < 3.0 or t > 8.0 else 0.0)
    assert not world.collided
    assert min(world.gaps) >= 0.33, f"{min(world.gaps):.3f} m"  # without the hold: 0.08 m
    assert max(entry[3] for entry in log[150:210]) < 0.05  # at most a creep as the filter coasts
    assert log[-1][0] == "FOLLOWING" and log[-1][3] > 0.1


def test_two_tight_right_bends_are_followed_without_braking_to_a_stop():
    # Round a right bend the straight line to the leader shrinks while both keep their speed. Held on
    # that line, the follower braked to a stop half-way round and let the leader out of view.
    bends = [("straight", 0.9), ("curve", "RIGHT"), ("straight", 0.6), ("curve", "RIGHT"), ("straight", 0.9)]
    for seed in (0, 1):
        world, planner, log = drive(bends, 10.0, seed=seed)
        assert not world.collided and min(world.gaps[30:]) > 0.3
        speeds = [entry[3] for entry in log[30:]]
        assert min(speeds) > 0.05, f"seed {seed}: braked to {min(speeds):.2f} m/s"
        assert max(abs(entry[4]) for entry in log) < 0.12


# --- a leader that behaves like a robot ------------------------------------------------------------

THREE = [("straight", 0.9), ("intersection", "LEFT"), ("straight", 0.9), ("intersection", "RIGHT"),
         ("straight", 0.9), ("intersection", "STRAIGHT"), ("straight", 0.9)]


def road_of(pieces):
    return sc.build_road(pieces)


def test_a_leader_pausing_at_each_line_and_stopping_inside_an_intersection_is_followed_through():
    road = road_of(THREE)
    pauses = [(line, 1.0) for line in road.stop_lines]  # the rules' stop at every line ...
    s_in, s_out, _ = road.intersections[1]
    pauses.append(((s_in + s_out) / 2, 3.0))  # ... and a stop for traffic in the middle of the RIGHT turn
    world, planner, log = drive(THREE, 45.0, leader_pauses=pauses)
    assert planner.crossing.turns == ["LEFT", "RIGHT", "STRAIGHT"]
    assert planner.detector.decisions == ["LEFT", "RIGHT", "STRAIGHT"] and planner.defaults_used == 0
    assert not world.collided and min(world.gaps[30:]) > 0.2


def _in_band(log) -> float:
    moving = [entry[5] for entry in log[30:] if entry[0] != "STOPPED" and entry[6]]
    return sum(abs(g - 0.45) <= 0.10 for g in moving) / len(moving)


def test_standing_at_its_own_lines_the_follower_catches_the_leader_up_in_the_crossing():
    # Both stop at every line (the rules: the leader 1 s, the follower 0.5 s at rest, as the realistic suite);
    # the leader, through first, drives on while the follower stands, and the follower falls 0.2-0.3 m behind
    # the band. Crossing at speed.turn_mps (0.20, the leader's speed) it caught up only on the road beyond:
    # 47-48 % in band here. speed.catch_up_mps while the leader is beyond the band: 63-66 %.
    road = road_of(THREE)
    pauses = [(line, 1.0) for line in road.stop_lines]
    for seed in (0, 1):
        world, planner, log = drive(THREE, 45.0, seed=seed, leader_pauses=list(pauses),
                                    sets=["intersection.pause_s=0.5"])
        assert planner.crossing.turns == ["LEFT", "RIGHT", "STRAIGHT"] and not world.collided
        assert min(world.gaps[30:]) >= 0.35  # never below the band on the way
        assert _in_band(log) >= 0.58, f"seed {seed}: {_in_band(log):.0%} in band"
        crossing = [entry[3] for entry in log if entry[0] in ("TURNING_LEFT", "GOING_STRAIGHT")]
        assert max(crossing) > planner.p.speed.turn_mps + 0.05


def test_a_leader_out_of_view_for_long_after_its_turn_is_searched_for_not_given_up():
    # Blind for 5 s once the leader is through the first intersection (its LEFT seen): the follower goes on at
    # the search speed, takes the LEFT, finds the leader again, and never stops for "leader lost" (it used to
    # after 3 s, for good while the leader stayed out of view).
    pieces = [("straight", 0.9), ("intersection", "LEFT"), ("straight", 2.1), ("intersection", "RIGHT"),
              ("straight", 0.9)]  # the RIGHT far enough on that the leader has not reached it when sight returns
    road = road_of(pieces)
    _, s_out, _ = road.intersections[0]
    blind = {}

    def hook(i, world, planner):
        if "from" not in blind and world.s_leader > s_out + 0.1:
            blind["from"] = i
        if "from" in blind:
            world.fov = 0.0 if i < blind["from"] + 150 else math.radians(80)

    world, planner, log = drive(pieces, 35.0, hook=hook)
    assert planner.crossing.turns == ["LEFT", "RIGHT"] and not world.collided
    blind_frames = log[blind["from"]:blind["from"] + 150]
    assert not any(entry[1] == "leader_lost" for entry in log)
    assert min(entry[3] for entry in blind_frames[100:]) > 0.1  # still driving, 3.3 s into the blind spell
    assert max(entry[3] for entry in blind_frames[100:]) <= planner.p.leader.search_mps + 1e-9


@pytest.mark.parametrize("drift_deg", [14.0, -14.0])
def test_a_trail_skewed_by_odometry_drift_is_not_followed_off_the_lane(drift_deg):
    # realistic suite, robotarium2 and regress_4way_adam seed 11: out of a RIGHT turn our odometry's heading
    # had drifted, and the leader's trail ahead with it; steering on it at catch-up speed the follower drove
    # on 14 deg off the lane, which the lane estimate said, and over the line. Here the drift is put in at
    # once, with the leader ahead on the straight before a bend.
    def hook(i, world, planner):
        if i == 60:
            planner.odom.pose.theta += math.radians(drift_deg)

    road = [("straight", 2.0), ("curve", "RIGHT"), ("straight", 2.0)]
    worst = {}
    for name, sets in (("guarded", []), ("trail only", ["trail.lane_guard_m=1.0"])):
        world, planner, log = drive(road, 14.0, hook=hook, sets=sets, leader_speed=0.3)
        assert not world.collided
        worst[name] = max(abs(entry[4]) for entry in log[60:])
    assert worst["trail only"] > 0.075, worst  # the case: the trail alone leads it 8 cm off
    assert worst["guarded"] < 0.065, worst


def blind_in_bends(i, world, planner):
    """A drive() hook: from the first frame on, the lane service gives no estimate on a bend."""
    if i:
        return
    observe = world.observe

    def observe_blind():
        frame = observe()
        here = world._f_index
        ahead = world.road.headings[min(here + 2, len(world.road.headings) - 1)]
        if abs(math.remainder(ahead - world.road.headings[here], math.tau)) > 1e-3:
            frame.lane = frame.lane.__class__(seq=frame.lane.seq, stamp=frame.lane.stamp, valid=False,
                                              status="wrong_way")
        return frame

    world.observe = observe_blind


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_leader_first_seen_far_into_a_bend_is_followed_round_it(seed):
    # ETH_small_intersect seed 12's start: the leader stands 0.6 m ahead, 70 deg into a sharp right bend,
    # its marker seen turned 67 deg from the line of sight (ArUco reads it so), and leaves the view as it
    # drives on; the lane service reads the bend badly (here: not at all). Its trail, begun inside the bend,
    # turned too little to be completed from its own first point; the trail ended part-way round and the
    # follower drove on out of the bend (here: it stops, lane lost, 0.64 m along).
    pieces = [("straight", 0.39), ("curve", "RIGHT"), ("straight", 1.5)]
    world, _, log = drive(pieces, 9.0, seed=seed, hook=blind_in_bends, facing_rad=math.radians(75))
    assert not world.collided
    assert "STOPPED" not in {entry[0] for entry in log}
    worst = max(abs(entry[4]) for entry in log)
    assert worst < 0.06, f"{100 * worst:.0f} cm off the lane centre"
    assert world.follower_s()[0] > 1.2, "short of the exit road"


def test_a_tight_right_at_catch_up_speed_is_pursued_from_where_the_robot_will_be():
    # With the robot's dead time in the loop, pure pursuit from the pose of now swung wide of a tight RIGHT at
    # speed (the follower, standing at its lines, crosses at speed.catch_up_mps to catch the leader up); at
    # 0.30 m/s one of three seeds lost the RIGHT. From the pose the commands in flight will have brought us to
    # (intersection.pursue_predicted) it keeps within a few centimetres at 0.35.
    road = road_of(THREE)
    pauses = [(line, 1.0) for line in road.stop_lines]
    worst = {}
    for name, sets in (("predicted", []), ("from now", ["intersection.pursue_predicted=false",
                                                        "speed.catch_up_mps.RIGHT=0.30"])):
        worst[name] = 0.0
        for seed in (0, 1, 2):
            world, planner, log = drive(THREE, 45.0, seed=seed, leader_pauses=list(pauses),
                                        sets=["intersection.pause_s=0.5", *sets])
            turned = planner.crossing.turns == ["LEFT", "RIGHT", "STRAIGHT"]
            worst[name] = max(worst[name], max(abs(entry[4]) for entry in log) if turned else math.inf)
            assert not world.collided
    assert worst["from now"] > 0.1, worst  # the case: wide by 10 cm or more, or a turn lost
    assert worst["predicted"] < 0.06, worst


def test_a_leader_out_of_view_round_a_right_is_caught_up_on_its_reckoned_gap():
    # The leader, through its line first, turns right and leaves the view while the follower stands at the line;
    # its trail's last fix is then no longer ahead of the turning follower, and the follower crossed at
    # speed.turn_mps, falling behind the band (realistic suite, regress_4way_adam seed 13: 7 % of the episode
    # above the band in RIGHTs with the leader out of view). leader.reckon_out_of_view takes its gap on from
    # the last one measured, less what we drove since, the leader at cruise speed at least: catch-up speed.
    pieces = [("straight", 0.9), ("intersection", "RIGHT"), ("straight", 1.5)]
    road = road_of(pieces)
    s_in, _, _ = road.intersections[0]
    fastest = {}
    for name, sets in (("reckoned", []), ("not", ["leader.reckon_out_of_view=false"])):
        blind = {}

        def hook(i, world, planner):
            if "from" not in blind and world.s_leader > s_in + 0.15:
                blind["from"] = i
            world.fov = 0.0 if "from" in blind and i < blind["from"] + 120 else math.radians(80)

        world, planner, log = drive(pieces, 16.0, hook=hook, leader_pauses=[(road.stop_lines[0], 1.0)],
                                    sets=["intersection.pause_s=0.5", *sets])
        assert planner.crossing.turns == ["RIGHT"] and not world.collided
        blind_right = [entry[3] for i, entry in enumerate(log)
                       if entry[0] == "TURNING_RIGHT" and blind["from"] <= i < blind["from"] + 120]
        fastest[name] = max(blind_right)
    p = planner_params.load()
    assert fastest["not"] <= p.speed.turn_mps + 1e-9, fastest  # the case
    assert fastest["reckoned"] >= p.speed.catch_up_mps.RIGHT - 0.01, fastest
