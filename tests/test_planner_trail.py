"""The leader's trail and the robot response in odometry: pure, no sim."""

from __future__ import annotations

import math

import pytest

from services.planner import params as planner_params
from services.planner.trail import LeaderTrail
from shared.odometry import Actuator, Odometry, Pose


def test_actuator_has_dead_time_then_lag():
    act = Actuator(delay_s=0.1, tau_v_s=0.2, tau_w_s=0.2)
    dt = 0.01
    v = [act.step(1.0, 0.0, dt)[0] for _ in range(100)]
    assert max(v[:9]) == 0.0  # nothing before the dead time
    # One time constant after the dead time: 1 - 1/e of the step.
    assert v[9 + 20] == pytest.approx(1 - math.exp(-1), abs=0.03)
    assert v[-1] == pytest.approx(1 - math.exp(-0.9 / 0.2), abs=0.03)


def test_odometry_through_the_response_counts_less_than_the_commands_on_a_start():
    raw, lagged = Odometry(), Odometry(Actuator(0.15, 0.2, 0.25))
    for _ in range(30):
        raw.advance(0.3, 0.0, 1 / 30)
        lagged.advance(0.3, 0.0, 1 / 30)
    assert raw.distance == pytest.approx(0.3)
    # 1 s after a start: 0.3 m/s x (1 s - dead time - one lag time constant), about 0.2 m, not 0.3.
    assert 0.17 < lagged.distance < 0.22


def test_pure_pursuit_on_a_straight_trail_steers_back_to_it():
    trail = LeaderTrail(camera_forward_m=0.0)
    # The leader's track: the x axis. We stand 5 cm to its left, heading along it.
    for i in range(60):
        trail.add(float(i), Pose(0.0, 0.0, 0.0), 0.05 + i * 0.01, 0.0)
    me = Pose(0.0, 0.05, 0.0)
    k = trail.curvature(me, 0.25)
    assert k is not None and k < 0  # steer right, towards the track
    assert trail.target(me, 2.0) is None  # the trail does not reach that far


def begun_bend_trail(r: float, me: Pose, straight_m: float = 0.2, turned_deg: float = 45.0, arc_fixes: int = 10,
                     **trail_args) -> LeaderTrail:
    """Fixes 1 cm apart straight ahead from 0.05 to ``straight_m``, then ``arc_fixes`` over the first
    ``turned_deg`` of a right bend of radius r (where the leader left the view), seen from ``me``."""
    trail = LeaderTrail(camera_forward_m=0.0, **trail_args)
    pts = [(0.05 + 0.01 * i, 0.0, 0.0) for i in range(round((straight_m - 0.05) / 0.01) + 1)]
    for i in range(1, arc_fixes + 1):
        a = math.radians(turned_deg) * i / arc_fixes
        pts.append((straight_m + r * math.sin(a), -(r - r * math.cos(a)), -a))
    for t, (x, y, h) in enumerate(pts):
        trail.add(float(t), me, math.hypot(x, y), math.atan2(y, x), h)
    return trail


def test_a_vanished_leader_half_way_round_a_right_bend_is_completed_to_a_quarter_circle():
    r = 0.175
    me = Pose(0.0, 0.0, 0.0)
    trail = begun_bend_trail(r, me)
    assert trail.extend_through_bend(30.0, {"LEFT": 0.41, "RIGHT": r}, math.radians(20), 0.3)
    end = trail.points[-1]
    assert end.heading == pytest.approx(-math.pi / 2, abs=0.02)  # the bend finished at 90 degrees
    # The exit road: r to the right of where the bend began, going straight down from there.
    assert end.x == pytest.approx(0.2 + r, abs=0.01)
    assert end.y == pytest.approx(-r - 0.3, abs=0.01)
    assert not trail.extend_through_bend(31.0, {"LEFT": 0.41, "RIGHT": r}, math.radians(20), 0.3)  # once
    trail.add(32.0, me, 0.3, 0.0)  # seen again far from where the guess went: the guess gives way
    assert not any(p.synthetic for p in trail.points)


def test_a_trail_begun_inside_a_bend_is_completed_from_our_own_heading():
    # ETH_small_intersect seed 12's start: the leader first seen 70 deg into a sharp right bend, its trail
    # turning 18 deg more before it left the view; from the trail alone that is no bend.
    r = 0.175
    me = Pose(0.0, 0.0, 0.0)
    trail = LeaderTrail(camera_forward_m=0.0)
    for i in range(11):
        a = math.radians(70 + 18 * i / 10)
        x, y = 0.2 + r * math.sin(a), -(r - r * math.cos(a))
        trail.add(float(i), me, math.hypot(x, y), math.atan2(y, x), -a)
    blind = LeaderTrail(camera_forward_m=0.0)
    blind.points = list(trail.points)
    assert not blind.extend_through_bend(30.0, {"LEFT": 0.41, "RIGHT": r}, math.radians(20), 0.3)
    assert trail.extend_through_bend(30.0, {"LEFT": 0.41, "RIGHT": r}, math.radians(20), 0.3, own_heading=0.0)
    end = trail.points[-1]
    assert end.heading == pytest.approx(-math.pi / 2, abs=0.02)
    assert end.y == pytest.approx(-r - 0.3, abs=0.01)  # the exit road, 0.3 m of it
    # Not from a heading that turned less than twice the bend's threshold: a follower 25 deg off its lane
    # behind a leader on a straight is no bend.
    straight = LeaderTrail(camera_forward_m=0.0)
    for i in range(11):
        straight.add(float(i), me, 0.3 + 0.01 * i, 0.0, math.radians(-25))
    assert not straight.extend_through_bend(30.0, {"LEFT": 0.41, "RIGHT": r}, math.radians(20), 0.3, own_heading=0.0)


def test_a_leader_seen_again_where_its_bend_was_completed_keeps_the_completed_bend_to_steer_round():
    r = 0.175
    trail = begun_bend_trail(r, Pose(0.0, 0.0, 0.0))
    assert trail.extend_through_bend(30.0, {"LEFT": 0.41, "RIGHT": r}, math.radians(20), 0.3)
    # We drive round the first part of the bend ourselves and the leader is seen again, 2 cm off the
    # guessed exit road, 0.2 m beyond the bend: the guessed bend between us and it stays.
    here = Pose(0.2 + r * math.sin(math.pi / 8), -(r - r * math.cos(math.pi / 8)), -math.pi / 8)
    trail.prune(31.0, here)
    seen = (0.2 + r + 0.02, -r - 0.2)
    lx, ly = here.to_local(*seen)
    trail.add(32.0, here, math.hypot(lx, ly), math.atan2(ly, lx), -math.pi / 2)
    assert trail.points[-1].synthetic is False and any(p.synthetic for p in trail.points)
    # Pure pursuit still steers round the bend (curvature near 1/r), not across it towards the new fix.
    assert trail.curvature(here, 0.25) < -0.8 / r
    gap, _ = trail.gap_along(here)
    assert gap > math.hypot(lx, ly) + 0.03  # along the bend, longer than the straight line


@pytest.mark.parametrize("off_m, kept", [(0.05, True), (0.15, True), (0.25, False)])
def test_a_leader_seen_again_a_little_off_its_completed_bend_keeps_the_bend_to_steer_round(off_m, kept):
    # realistic, loop_dyn_duckiebots seed 12: the leader left the view 25 deg into a tight right bend; a fix
    # beyond the bend came 0.14 m outside the guess (DOLO places a robot cut by the image's side 6-14 cm off,
    # and the guess starts from such fixes). With the guess dropped (bridge 0.10) pure pursuit from the bend's
    # start aimed straight at the new fix, cut across and took the follower 0.1 m into the oncoming lane.
    r = 0.175
    trail = begun_bend_trail(r, Pose(0.0, 0.0, 0.0), straight_m=0.3, turned_deg=25.0, arc_fixes=5,
                             bridge_m=planner_params.load().trail.bridge_m)
    assert trail.extend_through_bend(40.0, {"LEFT": 0.41, "RIGHT": r}, math.radians(20), 0.3)
    here = Pose(0.25, 0.0, 0.0)  # just short of the bend
    trail.prune(41.0, here)
    lx, ly = here.to_local(0.3 + r + off_m, -r - 0.2)  # 0.2 m down the exit road, off_m outside it
    trail.add(42.0, here, math.hypot(lx, ly), math.atan2(ly, lx), -math.pi / 2)
    assert any(p.synthetic for p in trail.points) is kept
    if kept:
        assert trail.curvature(here, 0.25) < -3.5  # round the bend (straight at the fix: -2.7 for 0.15 m off)
    else:
        assert trail.curvature(here, 0.25) > -2.5  # too far off for the guess to be the road: it gives way


def quarter_bend_trail(radius: float = 0.176, speed: float = 0.2, rate: float = 30.0) -> LeaderTrail:
    """A leader's trail seen from a follower standing at the origin: 0.3 m straight along x, then a right
    quarter circle, the leader at ``speed``; fixes of its marker as the camera (at the axle) sees them."""
    trail = LeaderTrail(camera_forward_m=0.0)
    me = Pose(0.0, 0.0, 0.0)
    s, t = 0.1, 0.0
    length = 0.3 + radius * math.pi / 2
    while s <= length:
        if s <= 0.3:
            x, y = s, 0.0
        else:
            a = (s - 0.3) / radius
            x, y = 0.3 + radius * math.sin(a), -radius * (1 - math.cos(a))
        trail.add(t, me, math.hypot(x, y), math.atan2(y, x))
        s += speed / rate
        t += 1 / rate
    return trail


def test_the_gap_along_a_bend_is_the_road_driven_not_the_straight_line():
    radius = 0.176
    trail = quarter_bend_trail(radius)
    gap, fix_t = trail.gap_along(Pose(0.0, 0.0, 0.0))
    road = 0.3 + radius * math.pi / 2  # from the camera (at the origin) to the leader's last fix
    end = trail.points[-1]
    assert gap == pytest.approx(road, abs=0.02)
    assert gap > math.hypot(end.x, end.y) + 0.05  # the chord is much shorter
    assert fix_t == end.t


def test_the_gap_along_ignores_the_measurements_scatter_and_a_trail_that_is_not_the_road_between_us():
    trail = LeaderTrail(camera_forward_m=0.0)
    for i in range(60):  # a straight trail, each fix 1 cm off to alternate sides
        trail.add(i / 30, Pose(0.0, 0.0, 0.0), 0.1 + i * 0.01, math.atan2(0.01 * (-1) ** i, 0.1 + i * 0.01))
    gap, _ = trail.gap_along(Pose(0.0, 0.0, 0.0))
    assert gap == pytest.approx(0.69, abs=0.05)  # walked fix by fix it would be ~1.2
    u_turn = LeaderTrail(camera_forward_m=0.0)
    for i in range(80):  # out 0.4 m and back alongside: the last fix is 0.1 m off, 0.8 m of road away
        a = i / 79 * math.pi
        u_turn.add(i / 30, Pose(0.0, 0.0, 0.0), *_polar(0.3 + 0.2 * math.sin(a), -0.05 + 0.05 * math.cos(a)))
    assert u_turn.gap_along(Pose(0.0, 0.0, 0.0)) is None


def _polar(x: float, y: float) -> tuple[float, float]:
    return math.hypot(x, y), math.atan2(y, x)


def test_the_leaders_speed_from_its_trail_and_zero_once_it_stands_still():
    trail = quarter_bend_trail(speed=0.2)
    last_t = trail.points[-1].t
    assert trail.leader_speed(last_t) == pytest.approx(0.2, abs=0.01)  # round the bend too: its chord over 0.5 s
    assert trail.leader_speed(last_t + 2.0) < 0.05  # seen standing there: no new fixes
    assert LeaderTrail(0.0).leader_speed(1.0) is None
