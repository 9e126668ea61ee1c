"""The road grid (services/planner/road.py) and what the planner does with it at a stop line."""

from __future__ import annotations

import math

import pytest

from services.planner import params as planner_params
from services.planner import state_machine as sm
from services.planner.core import Planner
from services.planner.road import RoadGrid, wrap_quarter
from shared import schema
from shared.odometry import Pose
from tests.planner_scenario import CAMERA_FORWARD


def planner(*sets: str) -> Planner:
    """A planner with the defaults and ``sets`` (as --set would give them)."""
    return Planner(planner_params.load(sets=sets), "prefer=aruco", camera_forward_m=CAMERA_FORWARD)


def test_wrap_quarter_folds_directions_a_quarter_turn_apart_together():
    for base in (0.03, -0.2):
        for k in range(-4, 5):
            assert wrap_quarter(base + k * math.pi / 2) == pytest.approx(base)


def test_the_grid_averages_noisy_road_directions_and_snaps_any_heading_to_a_road():
    grid = RoadGrid()
    for k in range(200):  # roads seen in all four directions, noisy, about a grid turned by 0.05 rad
        assert grid.fold_in(0.05 + (k % 4) * math.pi / 2 + 0.02 * (-1) ** k, math.radians(4) ** 2, 3.0)
    assert grid.angle == pytest.approx(0.05, abs=0.01)
    assert grid.road(0.3) == pytest.approx(0.05, abs=0.01)  # within 45 degrees of a road: that road
    assert grid.road(-1.4) == pytest.approx(0.05 - math.pi / 2, abs=0.01)
    assert grid.road(3.0) == pytest.approx(0.05 + math.pi, abs=0.01)


def test_the_grid_leaves_out_a_curves_road_and_follows_the_odometrys_drift_after_a_turn():
    measured, gate = math.radians(4) ** 2, 3.0
    grid = RoadGrid(variance=math.radians(5) ** 2)
    for _ in range(40):
        assert grid.fold_in(0.0, measured, gate)
    # A curve tile's road, 20 degrees off the grid, given by good estimates while we stand in the bend:
    # not along the grid, left out (the old fixed-weight average was 19 degrees off after 20 frames).
    assert not any(grid.fold_in(math.radians(20), measured, gate) for _ in range(30))
    assert grid.angle == pytest.approx(0.0, abs=1e-9)
    # Round a quarter turn the odometry's heading drifts: the same filter now takes a road 6 degrees off.
    grid.predict(math.pi / 2, 0.6, drift_per_rad=0.05, drift_var_per_m=math.radians(1) ** 2)
    for _ in range(30):
        assert grid.fold_in(math.pi / 2 + math.radians(6), measured, gate)
    assert grid.angle == pytest.approx(math.radians(6), abs=math.radians(1))


def test_standing_in_a_bend_with_good_estimates_leaves_the_grid_and_its_lane_centre_alone():
    p = planner()
    lanes = p.lanes
    for k in range(40):  # straight road along +x
        lanes.fold_in(_lane(k, 0.0, 0.0), Pose(0.01 * k, 0.0, 0.0), 0.01 * k, 0.0, along_grid=True)
    centre = lanes.grid.centre
    # Stopped in a bend, turned 20 degrees from the grid, aligned with the curve's road.
    for k in range(40, 80):
        lanes.fold_in(_lane(k, -0.03, 0.0), Pose(0.5, -0.05, math.radians(-20)), 0.4, 0.0, along_grid=True)
    assert lanes.grid.angle == pytest.approx(0.0, abs=math.radians(0.5))
    assert lanes.grid.centre == centre


def test_offset_from_the_remembered_lane_centre_and_its_memory():
    grid = RoadGrid(angle=0.0, centre=(1.0, -0.02, 5.0, 0.0))  # lane centre 2 cm right of y=0, along +x
    assert grid.offset_of(1.4, 0.01, 0.0, now_distance=5.3, memory_m=0.5) == pytest.approx(0.03)
    assert grid.offset_of(1.4, 0.01, 0.3, now_distance=5.3, memory_m=0.5) is not None  # the same road, skewed
    assert grid.offset_of(1.4, 0.01, 0.0, now_distance=5.6, memory_m=0.5) is None  # too long ago


def test_a_lane_centre_left_on_another_road_gives_no_offset():
    # Left on a road along +x half-way round a bend; the heading has since passed 45 degrees, so the
    # nearest road is along -y (a right bend) or +y, or the way back: none of them is the point's road.
    grid = RoadGrid(angle=0.0, centre=(1.0, -0.02, 5.0, 0.0))
    for road in (-math.pi / 2, math.pi / 2, math.pi):
        assert grid.offset_of(1.3, -0.25, road, now_distance=5.2, memory_m=0.5) is None


def _lane(seq, offset, heading, status="ok", stop=None, valid=True):
    return schema.LaneEstimate(seq=seq, stamp=seq / 30.0, valid=valid, status=status, confidence=0.9,
                               lateral_offset_m=offset, heading_rad=heading, stop_line_distance_m=stop)


def _target(seq, gap, yaw=0.0):
    return [("aruco", schema.Target(seq=seq, stamp=seq / 30.0, tracker="aruco", found=True, distance_m=gap,
                                    yaw_rad=yaw, confidence=0.9))]


def test_only_good_straight_road_estimates_move_the_grid():
    p = planner()
    for seq in range(10):
        p.step(_lane(seq, 0.0, 0.1), _target(seq, 0.45))  # good: the road is 0.1 rad right of our heading
    moved = p.grid.angle
    assert moved == pytest.approx(-0.1, abs=0.05)
    for seq, lane in enumerate([_lane(0, 0.0, 0.5, status="one_line"), _lane(0, 0.0, -0.3, stop=0.2),
                                _lane(0, 0.0, 0.6)], start=10):  # weak, by a stop line, too far off
        p.step(schema.LaneEstimate(**{**{f: getattr(lane, f) for f in lane.__struct_fields__}, "seq": seq}),
               _target(seq, 0.45))
    assert p.grid.angle == pytest.approx(moved, abs=1e-9)


def _approaching(p: Planner, gap: float) -> None:
    """Drive along a straight lane, then a stop line comes into view 0.5 m ahead and stays."""
    seq = 0
    for seq in range(40):
        p.step(_lane(seq, 0.0, 0.0), _target(seq, 0.45))
    for seq in range(40, 46):
        p.step(_lane(seq, 0.0, 0.0, stop=0.45 - 0.005 * (seq - 40)), _target(seq, gap))
    assert p.fsm.state == sm.APPROACHING_INTERSECTION


def test_a_leader_turning_ahead_does_not_make_the_approach_crawl():
    p = planner()
    _approaching(p, 0.45)
    for seq in range(46, 76):  # the leader turns (40 deg on): its marker closes in a straight line, at 0.1 m/s
        cmd, _ = p.step(_lane(seq, 0.0, 0.0, stop=0.42), _target(seq, 0.45 - 0.1 * (seq - 46) / 30 * 0.9, yaw=-0.7))
    assert cmd.linear_mps >= p.p.speed.approach_min_mps - 1e-9
    ahead = planner()
    _approaching(ahead, 0.45)
    for seq in range(46, 76):  # a leader straight ahead closing in as fast has slowed down (at its own line)
        cmd, _ = ahead.step(_lane(seq, 0.0, 0.0, stop=0.42), _target(seq, 0.45 - 0.1 * (seq - 46) / 30 * 0.9))
    assert cmd.linear_mps < 0.1
    short = planner()
    _approaching(short, 0.45)
    for seq in range(46, 76):  # but a gap below the band may slow us as much as it needs
        cmd, _ = short.step(_lane(seq, 0.0, 0.0, stop=0.42), _target(seq, 0.30))
    assert cmd.linear_mps < p.p.speed.approach_min_mps


def _following_a_leader_turning_beyond_a_line(*sets: str) -> list[float]:
    """FOLLOWING, a stop line in view but not yet near (0.77 m from the axle), the leader turning 80 degrees
    right through the intersection beyond it: its straight-line gap closes at 0.1 m/s from 0.50 m."""
    p = planner(*sets)
    for seq in range(40):
        p.step(_lane(seq, 0.0, 0.0), _target(seq, 0.50))
    speeds = []
    for seq in range(40, 70):
        gap = 0.50 - 0.1 * (seq - 40) / 30
        target = [("aruco", schema.Target(seq=seq, stamp=seq / 30.0, tracker="aruco", found=True, distance_m=gap,
                                          yaw_rad=-1.4, bearing_rad=-0.3, confidence=0.9))]
        cmd, _ = p.step(_lane(seq, 0.0, 0.0, stop=0.70), target)
        assert p.fsm.state == sm.FOLLOWING
        speeds.append(cmd.linear_mps)
    return speeds


def test_a_leader_turning_beyond_the_line_ahead_does_not_stop_the_follower_short_of_it():
    # regress_4way_adam seed 0 with DOLO, which sees the turning leader side on: the follower braked to a
    # stop short of its line and fell behind the band through the turn that followed.
    # (Off by default, services/planner/defaults.yaml says why; this is the option at work.)
    rolling = _following_a_leader_turning_beyond_a_line("gap.roll_behind_turning_leader=true")
    assert min(rolling[10:]) >= planner().p.speed.approach_min_mps - 1e-9
    braking = _following_a_leader_turning_beyond_a_line()
    assert braking[-1] < 0.5 * planner().p.speed.approach_min_mps


def test_the_approach_steers_back_onto_the_remembered_lane_when_estimates_go_wrong():
    p = planner("trail.enabled=false")  # no leader's trail to steer by either: the lane or the grid
    _approaching(p, 0.45)
    # near the line the lane estimate goes bad (lines end): it claims we are 0.4 rad right of the lane;
    # the leader turns beyond the line (so we roll on to it: a leader straight ahead as near would hold us)
    for seq in range(46, 52):
        cmd, _ = p.step(_lane(seq, 0.0, -0.4, status="one_line", stop=0.3), _target(seq, 0.45, yaw=-0.7))
    # we are in fact on the lane centre, aligned: no hard correction to the left
    assert abs(cmd.angular_radps) < 0.3
    q = planner("trail.enabled=false", "road.approach_on_grid=false")
    _approaching(q, 0.45)
    for seq in range(46, 52):
        cmd_q, _ = q.step(_lane(seq, 0.0, -0.4, status="one_line", stop=0.3), _target(seq, 0.45, yaw=-0.7))
    assert cmd_q.angular_radps > 0.5  # the lane PID believes the bad estimate


def _approach_after_a_bend(*sets: str) -> float:
    """The yaw rate entering an approach just out of a right bend, with the lane centre last remembered on
    the road before the bend (the bend's own estimates are too skewed to fold in)."""
    p = planner("trail.enabled=false", *sets)
    for seq in range(40):  # straight road along +x: the grid and a lane-centre point on it
        p.step(_lane(seq, 0.0, 0.0), _target(seq, 0.45))
    x, y = p.odom.pose.x, p.odom.pose.y
    p.odom.pose = Pose(x + 0.2, y - 0.2, -1.2)  # round the bend, 69 degrees right: the nearest road is -y
    cmd = None
    for seq in range(40, 46):  # 0.37 rad left of the new road, 2 cm left of its lane centre; a line ahead
        cmd, _ = p.step(_lane(seq, 0.02, 0.37, stop=0.45 - 0.005 * (seq - 40)), _target(seq, 0.45, yaw=-0.7))
    assert p.fsm.state == sm.APPROACHING_INTERSECTION
    return cmd.angular_radps


def test_a_lane_centre_left_before_a_bend_does_not_steer_the_approach_after_it():
    # Measured against the old road's lane centre the offset is 20 cm: full lock, as in udem1 seed 2
    # (-4 rad/s for 5 frames, 53 degrees off the road). The lane estimate alone gives a moderate turn back.
    lane_only = _approach_after_a_bend("road.approach_on_grid=false")
    assert -2.0 < lane_only < 0.0
    assert _approach_after_a_bend() == pytest.approx(lane_only, abs=1e-9)


def _false_stop_line_in_a_curve(*sets: str) -> tuple[str, float]:
    """(state, yaw rate) in a tight right curve, on its lane, when a red blob ahead reads as a stop line; the
    curve's estimates weak (0.45), as they were."""
    p = planner("trail.enabled=false", *sets)
    for seq in range(40):  # straight road along +x: the grid and a lane-centre point on it
        p.step(_lane(seq, 0.0, 0.0), _target(seq, 0.45))
    x, y = p.odom.pose.x, p.odom.pose.y
    p.odom.pose = Pose(x + 0.15, y - 0.05, math.radians(-25))  # into the curve: the nearest grid road is +x
    cmd = None
    for seq in range(40, 52):  # on the curve's lane centre, along its tangent; from seq 44 the blob 0.5 m ahead
        lane = schema.LaneEstimate(seq=seq, stamp=seq / 30.0, valid=True, confidence=0.45, lateral_offset_m=0.0,
                                   heading_rad=0.0, curvature_per_m=-5.5, curvature_ahead_per_m=-5.5,
                                   stop_line_distance_m=0.5 - 0.005 * (seq - 44) if seq >= 44 else None)
        cmd, _ = p.step(lane, _target(seq, 0.6))  # the leader on ahead, out of the band: we drive
    return p.fsm.state, cmd.angular_radps


def test_a_false_stop_line_in_a_curve_does_not_steer_the_approach_along_the_grid():
    # loop_obstacles seed 11 (realistic suite; the map has no intersection): a red blob in a right curve made a
    # stop line; steering along the grid road (left of the curve's lane) took the follower across
    # into the other lane. Entered in a bend, the approach steers as it would without the grid.
    state, omega = _false_stop_line_in_a_curve()
    _, lane_only = _false_stop_line_in_a_curve("road.approach_on_grid=false")
    assert state == sm.APPROACHING_INTERSECTION
    assert lane_only < -0.5 and omega == pytest.approx(lane_only, abs=1e-9)  # on round the right curve
    _, on_grid = _false_stop_line_in_a_curve("driving.straight_max_radps=100")  # every approach on the grid
    assert on_grid > 0.5  # the grid's road: a hard left


def test_an_approach_entered_straight_keeps_to_the_grid_through_its_own_corrections():
    p = planner("trail.enabled=false")
    _approaching(p, 0.45)
    assert p.law.approach_on_grid
    assert p.law._approach_lane(p.odom.pose, _lane(46, 0.0, 0.0), turning_radps=2.0) is not None
    p.law.command(sm.FOLLOWING, _lane(47, 0.0, 0.0), 1 / 30, p.odom.pose, None, None, 0.0)
    assert not p.law.approach_on_grid  # out of the approach: the next one decides again


def _path_lead_in(*sets: str) -> float:
    """The direction the intersection path starts in, after a 0.2 rad heading drift just before the line."""
    # No leader crossing to go by: our own estimate only.
    p = planner("intersection.entry_from_leader=false", *sets)
    _approaching(p, 0.45)
    p.odom.pose = Pose(p.odom.pose.x, p.odom.pose.y, -0.2)  # drifted 0.2 rad right before the line
    p.queue.push("RIGHT")
    lane = _lane(99, 0.0, 0.0, valid=False, status="no_lines")
    p.actions.start_path("RIGHT", p.odom.pose, lane, 3.0)
    points = p.crossing.path.path.points
    return math.atan2(points[1][1] - points[0][1], points[1][0] - points[0][0])


def test_the_intersection_path_is_laid_along_the_grid_road_not_our_heading():
    assert _path_lead_in() == pytest.approx(0.0, abs=0.02)  # along the road, not along our drifted heading
    assert _path_lead_in("road.use_grid=false") == pytest.approx(-0.2, abs=0.02)


def test_the_road_at_a_line_is_the_grid_direction_the_lane_estimate_points_to():
    # robotarium2 seed 11: the follower reached its stop line 54 deg off the road; the grid direction nearest
    # its heading was the cross street, and its STRAIGHT went along that, off the road. The lane estimate
    # (heading +0.94 rad, right here) only has to pick which of the four directions.
    p = planner()
    pose = Pose(0.0, 0.0, math.radians(54))
    on_lane = schema.LaneEstimate(seq=0, stamp=0.0, valid=True, heading_rad=math.radians(54), confidence=0.8)
    assert p.lanes.grid_lane(pose, 0.0, on_lane)[0] == pytest.approx(0.0, abs=1e-6)
    assert p.lanes.grid_lane(pose, 0.0)[0] == pytest.approx(math.pi / 2, abs=1e-6)  # no estimate: our heading's


def test_a_weak_lane_estimate_at_the_line_does_not_turn_the_road():
    # ETH_large_intersect seed 11: at a 3-way's line the lane estimate read the cross street's lines, +74 to
    # +80 deg at confidence 0.1-0.4; taken for the road it laid the RIGHT along the cross street and the
    # follower spun round. Only a confident estimate picks the road; a weak one leaves it to our heading.
    p = planner()
    pose = Pose(0.0, 0.0, math.radians(-1))
    weak = schema.LaneEstimate(seq=0, stamp=0.0, valid=True, heading_rad=math.radians(80), confidence=0.08)
    assert p.lanes.grid_lane(pose, 0.0, weak)[0] == pytest.approx(0.0, abs=1e-6)
    one_line = schema.LaneEstimate(seq=0, stamp=0.0, valid=True, status="one_line", heading_rad=math.radians(80),
                                   confidence=0.9)
    assert p.lanes.grid_lane(pose, 0.0, one_line)[0] == pytest.approx(0.0, abs=1e-6)
    confident = schema.LaneEstimate(seq=0, stamp=0.0, valid=True, heading_rad=math.radians(80), confidence=0.8)
    assert p.lanes.grid_lane(pose, 0.0, confident)[0] == pytest.approx(-math.pi / 2, abs=1e-6)


def test_the_lane_guard_takes_over_on_straight_road_only():
    # ETH_small_intersect seed 12, with lane estimates on sharp bends: in a right bend, turning at 1.1 rad/s on
    # the leader's trail, a confident estimate (2 cm right, turned 16 deg right of the lane's tangent) put the
    # straight look-ahead 10 cm off, the guard took over, steered left and the follower left the road.
    p = planner()
    law = p.law
    off_lane = schema.LaneEstimate(seq=0, stamp=0.0, valid=True, lateral_offset_m=-0.021,
                                   heading_rad=math.radians(-16), confidence=0.8)
    assert abs(law.lane_ctl.error(off_lane.lateral_offset_m, off_lane.heading_rad)) >= p.p.trail.lane_guard_m
    assert not law._lane_guard(off_lane, turning_radps=-1.1)  # in the bend: the trail steers
    assert law._lane_guard(off_lane, turning_radps=-0.1)  # on a straight: the lane PID
    assert law._lane_guard(off_lane, turning_radps=0.9)  # ... and keeps steering while it corrects


def test_the_lane_guard_holds_through_its_estimates_confidence_flicker():
    # udem1 seed 12 (realistic suite): coming out of a left bend the follower, turned 40-49 deg right of the lane
    # and 5-12 cm right of its centre, had estimates saying so at confidence 0.53-0.72 from frame to frame. Held
    # only by estimates as good as those that engage it (0.6), the guard steered one frame in two; the trail
    # steered the rest and the follower left the road.
    p = planner("trail.lane_guard_hold_confidence=0.4")  # opt-in since 8666fea (defaults.yaml says why)
    law = p.law
    tp = p.p.trail

    def off_lane(confidence):
        return schema.LaneEstimate(seq=0, stamp=0.0, valid=True, lateral_offset_m=-0.118,
                                   heading_rad=math.radians(-38), confidence=confidence)

    assert tp.lane_guard_hold_confidence <= 0.45 < 0.59 < tp.lane_guard_confidence <= 0.72
    assert not law._lane_guard(off_lane(0.59), turning_radps=0.3)  # too weak to take over ...
    assert law._lane_guard(off_lane(0.72), turning_radps=0.3)  # ... this one takes over
    for confidence in (0.59, 0.45, 0.63, 0.53):
        assert law._lane_guard(off_lane(confidence), turning_radps=2.5), confidence  # held while it corrects
    assert not law._lane_guard(off_lane(tp.lane_guard_hold_confidence - 0.05), turning_radps=2.5)  # weaker: let go
