"""Unit tests of the planner's parts: PID, gap controller, Bézier turns, pure pursuit, queue, trackers."""

from __future__ import annotations

import math

import pytest

from services.planner import params as planner_params
from services.planner.control import PID, GapController, LaneController, RateLimiter
from services.planner.manoeuvre import ActionQueue, ManoeuvreDetector
from services.planner.trackers import KF1D, Policy, TrackerPolicy
from services.planner.turns import LEFT, RIGHT, STRAIGHT, PurePursuit, intersection_curve, plan_through
from shared import schema
from shared.contract import FOLLOWER_RESPONSE
from shared.geometry import wrap_angle
from shared.odometry import Actuator, Odometry, Pose

DT = 1.0 / 30.0
TILE, C = 0.585, 0.117


# --- PID and lane following ------------------------------------------------------


def test_pid_derivative_acts_on_the_measurement_so_a_setpoint_step_gives_no_kick():
    pid = PID(kp=1.0, ki=0.0, kd=5.0, out_limit=100, i_limit=10)
    pid.update(0.0, 0.0, DT)
    assert pid.update(1.0, 0.0, DT) == pytest.approx(1.0)  # only kp*error: no kd term from the step
    out = pid.update(1.0, 0.5, DT)  # measurement moved toward the setpoint: derivative opposes it
    assert out < 0.5


def test_pid_integral_is_clamped_and_does_not_wind_up_while_saturated():
    pid = PID(kp=0.0, ki=10.0, kd=0.0, out_limit=1.0, i_limit=0.5)
    for _ in range(300):
        pid.update(1.0, 0.0, DT)
    assert pid.integral == pytest.approx(0.5)
    pid = PID(kp=5.0, ki=10.0, kd=0.0, out_limit=1.0, i_limit=10.0)
    for _ in range(300):  # error 1 saturates the output through kp alone: integration must stop
        pid.update(1.0, 0.0, DT)
    assert pid.integral < 0.5
    # and it recovers at once when the error flips
    assert pid.update(-0.1, 0.0, DT) < 0


def unicycle_lane(ctl: LaneController, d0: float, phi0: float, v: float, kappa: float, seconds: float):
    """Lane-relative kinematics: d' = v sin(phi), phi' = omega - v*kappa."""
    d, phi, trace = d0, phi0, []
    for _ in range(int(seconds / DT)):
        omega = ctl.update(d, phi, v, DT)
        d += v * math.sin(phi) * DT
        phi += (omega - v * kappa) * DT
        trace.append(d)
    return d, phi, trace


def lane_ctl():
    return LaneController(kp=12.0, ki=6.0, kd=0.1, lookahead_m=0.15, omega_max=4.0, i_limit=2.0, d_tau_s=0.05,
                          min_speed_mps=0.02)


def test_lane_pid_recentres_from_an_offset_without_overshooting_off_the_lane():
    d, phi, trace = unicycle_lane(lane_ctl(), 0.10, 0.0, 0.25, 0.0, 5.0)
    assert abs(d) < 0.005 and abs(phi) < 0.05  # the integral bleeds off the last degree slowly
    assert min(trace) > -0.03  # at most a small overshoot past the centre


@pytest.mark.parametrize("kappa", [1 / 0.409, -1 / 0.175])  # Duckietown's left and right curves
def test_lane_pid_integral_holds_a_curve_with_no_steady_offset(kappa):
    d, phi, trace = unicycle_lane(lane_ctl(), 0.0, 0.0, 0.2, kappa, 6.0)
    assert max(abs(x) for x in trace) < 0.08  # entering the curve, before the integral has built up
    assert abs(d) < 0.01  # the integral supplies omega = v*kappa


def test_lane_pid_does_not_steer_or_integrate_standing_still():
    ctl = lane_ctl()
    assert ctl.update(0.1, 0.2, 0.0, DT) == 0.0
    assert ctl.pid.integral == 0.0


def lagged_lane(ctl: LaneController, d0: float, phi0: float, v: float, kappa: float, seconds: float,
                known_curvature: bool = False) -> list[float]:
    """As unicycle_lane, with the robot's response to the commands in the loop (dead time, then lags), as the
    sim's DB18 model and the real robot have it: the offsets, frame by frame. ``known_curvature``: the lane
    estimate gives the controller the bend's curvature (else 0, as the default lane fit nearly does)."""
    robot = Actuator(FOLLOWER_RESPONSE.delay_s, FOLLOWER_RESPONSE.tau_v_s, FOLLOWER_RESPONSE.tau_w_s)
    for _ in range(30):
        robot.step(v, 0.0, DT)  # already rolling at v
    d, phi, trace = d0, phi0, []
    for _ in range(int(seconds / DT)):
        omega = ctl.update(d, phi, v, DT, kappa if known_curvature else 0.0)
        v_now, omega_now = robot.step(v, omega, DT)
        d += v_now * math.sin(phi) * DT
        phi += (omega_now - v_now * kappa) * DT
        trace.append(d)
    return trace


def shipped_lane_ctl(**changes) -> LaneController:
    """The lane controller with the planner's defaults (``changes``: lane parameters replaced)."""
    return LaneController.from_params(planner_params.load(sets=[f"lane.{k}={v}" for k, v in changes.items()]).lane)


@pytest.mark.parametrize("v", [0.2, 0.25, 0.45])
def test_with_the_robots_lag_the_lane_loop_settles_at_any_speed(v):
    # robotarium2 seed 11 (realistic suite): 6 cm off and turned 19 deg out, approaching its line at 0.25 m/s,
    # the follower weaved to -41 and +52 deg and over the lines; the same in this loop with the old gains.
    start = (0.063, math.radians(18.8))
    old = lagged_lane(shipped_lane_ctl(lookahead_m=0.15, schedule_mps=0.0), *start, v, 0.0, 6.0)
    assert max(abs(d) for d in old[-60:]) > 0.05, "the old gains ring on (the case)"
    trace = lagged_lane(shipped_lane_ctl(), *start, v, 0.0, 6.0)
    assert max(abs(d) for d in trace) < 0.13  # the heading out carries it on at first, the lag before it acts
    assert max(abs(d) for d in trace[-60:]) < 0.025, f"still {max(abs(d) for d in trace[-60:]):.3f} m off"


@pytest.mark.parametrize("kappa", [1 / 0.409, -1 / 0.175])
def test_with_the_robots_lag_a_curve_at_cruise_is_held(kappa):
    trace = lagged_lane(shipped_lane_ctl(), 0.0, 0.0, 0.2, kappa, 6.0)
    assert max(abs(d) for d in trace) < 0.08 and abs(trace[-1]) < 0.03


@pytest.mark.parametrize("kappa", [1 / 0.428, -1 / 0.183])
def test_a_bends_curvature_from_the_lane_estimate_keeps_the_robot_on_the_bend(kappa):
    # Without it the integral builds the bend's yaw rate only from the offset it causes: entering the right
    # bend at cruise the robot swings 7 cm wide of the lane centre (3 cm in the left one) with the robot's lag;
    # told, 3 cm (1.3 cm).
    blind = lagged_lane(shipped_lane_ctl(), 0.0, 0.0, 0.2, kappa, 4.0)
    told = lagged_lane(shipped_lane_ctl(), 0.0, 0.0, 0.2, kappa, 4.0, known_curvature=True)
    assert max(abs(d) for d in told) < 0.5 * max(abs(d) for d in blind)
    off = lagged_lane(shipped_lane_ctl(curvature_feedforward=0.0), 0.0, 0.0, 0.2, kappa, 4.0, known_curvature=True)
    assert off == blind  # 0 turns the feed-forward off


def test_the_feed_forward_takes_the_curvature_past_a_change_once_it_is_near():
    ctl = shipped_lane_ctl(curvature_lead_s=0.4)
    assert ctl.curvature_for(0.0, -5.46, 0.30, 0.2) == 0.0  # the bend begins 0.3 m ahead: 1.5 s away
    assert ctl.curvature_for(0.0, -5.46, 0.05, 0.2) == -5.46  # 0.25 s away: turn in now
    assert ctl.curvature_for(2.34, 2.34, 0.0, 0.2) == 2.34  # one piece


def test_the_lane_gains_fall_and_the_look_ahead_grows_above_the_schedule_speed():
    ctl = shipped_lane_ctl()
    assert ctl.scale(0.1) == ctl.scale(ctl.schedule_mps) == 1.0
    assert ctl.scale(2 * ctl.schedule_mps) == pytest.approx(2.0)
    assert ctl.error(0.0, 0.1, 2 * ctl.schedule_mps) == pytest.approx(2 * ctl.error(0.0, 0.1, 0.1))


# --- gap controller ------------------------------------------------------------


def gap_ctl():
    return GapController(target_m=0.45, band_m=0.10, kp=1.2, v_max=0.45)


def test_gap_controller_matches_the_leader_at_the_target_and_stops_for_a_stopped_leader():
    g = gap_ctl()
    assert g.speed(0.45, 0.0, 0.2) == pytest.approx(0.2)  # steady: keep the leader's speed
    assert g.speed(0.30, -0.2, 0.2) == 0.0  # closing on a stopped leader: stop
    assert g.speed(1.5, 0.0, 0.4) == 0.45  # far behind: capped
    assert g.in_band(0.54) and not g.in_band(0.56)


def test_gap_controller_converges_into_the_band_behind_a_moving_leader():
    g, rate = gap_ctl(), RateLimiter(1.0, 2.0)
    gap, v, leader_v, in_band = 0.9, 0.0, 0.2, []
    last_gap = gap
    for i in range(int(10 / DT)):
        closing = (gap - last_gap) / DT
        last_gap = gap
        v = rate.update(g.speed(gap, closing, v), DT)
        gap += (leader_v - v) * DT
        in_band.append(g.in_band(gap))
    assert abs(gap - 0.45) < 0.02
    assert all(in_band[-150:])
    assert gap > 0.3  # never came close to the stop distance


def test_rate_limiter_bounds_acceleration():
    r = RateLimiter(accel=1.0, decel=2.0)
    assert r.update(1.0, 0.1) == pytest.approx(0.1)
    assert r.update(0.0, 0.02) == pytest.approx(0.06)


# --- Bézier turns and pure pursuit ----------------------------------------------


@pytest.mark.parametrize("action,end,heading,radius", [
    (LEFT, (TILE / 2 + C, TILE / 2 + C), math.pi / 2, TILE / 2 + C),
    (RIGHT, (TILE / 2 - C, -(TILE / 2 - C)), -math.pi / 2, TILE / 2 - C),
    (STRAIGHT, (TILE, 0.0), 0.0, None),
])
def test_bezier_turns_end_in_the_exit_lane_tangent_to_it(action, end, heading, radius):
    curve = intersection_curve(action, TILE, C)
    assert curve.point(0.0) == (0.0, 0.0) and curve.heading(0.0) == pytest.approx(0.0)
    assert curve.point(1.0) == pytest.approx(end)
    assert curve.heading(1.0) == pytest.approx(heading)
    if radius is None:
        assert all(curve.curvature(t / 10) == pytest.approx(0.0) for t in range(11))
    else:
        # Close to a quarter circle: curvature within 10% of 1/r along the way, and + for left.
        for t in (0.1, 0.5, 0.9):
            k = curve.curvature(t)
            assert math.copysign(1, k) == (1 if action == LEFT else -1)
            assert abs(abs(k) * radius - 1.0) < 0.1
        mid = curve.point(0.5)
        centre = (0.0, radius if action == LEFT else -radius)
        assert math.dist(mid, centre) == pytest.approx(radius, rel=0.01)


@pytest.mark.parametrize("action,lookahead", [(LEFT, 0.15), (RIGHT, 0.10), (STRAIGHT, 0.20)])
def test_pure_pursuit_on_odometry_follows_each_turn_within_2cm(action, lookahead):
    start = Pose(1.0, 2.0, 0.7)  # anywhere in the odometry frame
    path = plan_through(action, start, lead_in_m=0.05, tile_m=TILE, lane_offset_m=C, run_out_m=0.15)
    pp = PurePursuit(path, lookahead, finish_m=0.02, run_out_m=0.15)
    odo = Odometry()
    odo.pose = Pose(start.x - 0.05 * math.cos(0.7), start.y - 0.05 * math.sin(0.7), 0.7)
    worst = 0.0
    for _ in range(int(8 / DT)):
        if pp.done:
            break
        v = 0.2
        odo.advance(v, v * pp.curvature(odo.pose), DT)
        worst = max(worst, pp.cross_track(odo.pose))
    assert pp.done
    assert worst < 0.02
    assert wrap_angle(odo.pose.theta - path.end_heading) == pytest.approx(0.0, abs=math.radians(10))


def test_odometry_integrates_a_full_circle_back_to_the_start():
    odo = Odometry()
    for _ in range(300):
        odo.advance(0.2, 0.2 / 0.3, 2 * math.pi * 0.3 / 0.2 / 300)
    assert (odo.pose.x, odo.pose.y) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert odo.distance == pytest.approx(2 * math.pi * 0.3)


# --- action queue and manoeuvre detection ----------------------------------------


def test_action_queue_is_fifo_bounded_and_refuses_junk():
    q = ActionQueue(max_len=3)
    for a in (LEFT, RIGHT, STRAIGHT, LEFT):
        q.push(a)
    assert q.items() == [RIGHT, STRAIGHT, LEFT]
    assert q.pop() == RIGHT and q.peek() == STRAIGHT and len(q) == 2
    with pytest.raises(ValueError):
        q.push("UTURN")


def leader_through(action: str, noise=0.0, stop_after: float = 1.0, unseen: tuple[float, float] = (0.0, 0.0)):
    """Feed a detector a follower parked 0.5 m before a stop line and a leader driving through it; not seen
    while it is ``unseen`` (from, to) metres past the line."""
    import random

    rng = random.Random(3)
    q = ActionQueue()
    det = ManoeuvreDetector(q)
    pose = Pose(0.0, 0.0, 0.0)
    det.observe_stop_line(pose, 0.5, 0.0, 0.0)
    curve = intersection_curve(action, TILE, C)
    t = 0.0
    # The leader's marker: 0.3 m before the line, then along the path, 0.2 m/s.
    for i in range(int(4.0 / DT)):
        s = -0.3 + 0.2 * t
        if s < 0:
            x, y, h = 0.5 + s, 0.0, 0.0
        else:
            u = min(1.0, s / max(1e-6, stop_after))
            px, py = curve.point(u)
            x, y, h = 0.5 + px, py, curve.heading(u)
        d, b = math.hypot(x, y), math.atan2(y, x)
        if abs(b) < math.radians(40) and not unseen[0] <= s < unseen[1]:  # in the camera's view
            det.observe_leader(t, pose, d + rng.gauss(0, noise), b + rng.gauss(0, noise), h + rng.gauss(0, 5 * noise))
        det.update(t)
        t += DT
    return q, det


@pytest.mark.parametrize("action", [LEFT, RIGHT, STRAIGHT])
@pytest.mark.parametrize("noise", [0.0, 0.02])
def test_detector_queues_what_the_leader_did_at_the_intersection(action, noise):
    q, det = leader_through(action, noise, stop_after={LEFT: 0.64, RIGHT: 0.27, STRAIGHT: 0.585}[action])
    assert q.items() == [action]
    assert det.decisions == [action]


def test_detector_waits_out_a_leader_lost_early_in_its_turn_rather_than_call_it_straight():
    # tests/test_e2e.py, with ArUco alone (DOLO killed): the marker lost for a moment 0.13 m into a LEFT,
    # turned 17 deg so far, and the detector queued STRAIGHT (lost with under 20 deg, half of straight_m
    # driven); the follower went straight on at a T junction and off the road. Seen again, turned: LEFT.
    q, det = leader_through(LEFT, stop_after=0.64, unseen=(0.13, 0.35))
    assert det.decisions == [LEFT]
    # a leader that goes straight and is lost just as far past the line is called STRAIGHT once seen again
    q, det = leader_through(STRAIGHT, stop_after=0.585, unseen=(0.13, 0.35))
    assert det.decisions == [STRAIGHT]


def test_detector_ignores_a_leader_turning_in_a_curve_without_a_stop_line():
    q = ActionQueue()
    det = ManoeuvreDetector(q)
    for i in range(90):
        t = i * DT
        det.observe_leader(t, Pose(), 0.45, 0.3, min(1.5, t))  # yaws hard left
        det.update(t)
    assert q.items() == []


def test_detector_force_decides_from_the_last_bearing_or_the_default():
    q = ActionQueue()
    det = ManoeuvreDetector(q)
    assert det.force(0.0, STRAIGHT) == STRAIGHT  # nothing seen at all: the default
    det.observe_stop_line(Pose(), 0.3, 0.0, 0.0)
    det.observe_leader(0.0, Pose(), 0.45, 0.5, 0.2)  # past the line, far left, barely turned
    assert det.force(0.1, STRAIGHT) == LEFT


# --- trackers ----------------------------------------------------------------------


def target(name, t, found=True, distance=0.45, bearing=0.0, yaw=0.0, confidence=0.9):
    return schema.Target(seq=int(round(t / DT)), stamp=t, tracker=name, found=found, distance_m=distance,
                         bearing_rad=bearing, yaw_rad=yaw, confidence=confidence if found else 0.0)


def test_policy_parsing():
    assert Policy.parse("prefer=aruco,dolo") == Policy("prefer", ("aruco", "dolo"))
    assert str(Policy.parse(" fuse ")) == "fuse"
    for bad in ("prefer=", "best", ""):
        with pytest.raises(ValueError):
            Policy.parse(bad)


def test_prefer_uses_the_first_fresh_tracker_and_drops_a_stale_one():
    tp = TrackerPolicy(Policy.parse("prefer=a,b"))
    for i in range(10):
        t = i * DT
        tp.observe("b", target("b", t, distance=0.60))
        tp.observe("a", target("a", t, distance=0.40))
        leader = tp.update(t)
    assert tp.in_use == "a" and leader.distance_m == pytest.approx(0.40, abs=0.01)
    # a goes silent: b is used within the stale time, and the estimate never drops out
    last_a = 9 * DT
    switched_at = None
    for i in range(10, 30):
        t = i * DT
        tp.observe("b", target("b", t, distance=0.60))
        leader = tp.update(t)
        assert leader is not None
        if tp.in_use == "b" and switched_at is None:
            switched_at = t
    assert switched_at is not None and switched_at - last_a <= tp.stale_s + 1e-9
    assert leader.distance_m == pytest.approx(0.60, abs=0.02)


def test_prefer_falls_back_to_a_later_tracker_that_sees_when_the_first_is_blind():
    tp = TrackerPolicy(Policy.parse("prefer=aruco,dolo"))
    for i in range(30):
        t = i * DT
        tp.observe("aruco", target("aruco", t, found=i < 10))
        tp.observe("dolo", target("dolo", t, distance=0.5))
        leader = tp.update(t)
    assert tp.in_use == "dolo" and leader is not None
    assert "aruco" in tp.fresh_names(29 * DT)  # blind is not stale


def test_unlisted_trackers_come_after_listed_ones():
    tp = TrackerPolicy(Policy.parse("prefer=b"))
    tp.observe("a", target("a", 0.0))
    tp.observe("b", target("b", 0.0))
    tp.update(0.0)
    assert tp.in_use == "b" and tp.fresh_names(0.0) == ["b", "a"]


def test_vanished_tracker_is_dropped_at_once_and_taken_back_when_it_returns():
    tp = TrackerPolicy(Policy.parse("prefer=a,b"))
    for name in ("a", "b"):
        tp.set_alive(name, True)
    tp.observe("a", target("a", 0.0))
    tp.observe("b", target("b", 0.0))
    tp.update(0.0)
    assert tp.in_use == "a"
    tp.set_alive("a", False)
    tp.observe("b", target("b", DT))
    tp.observe("a", target("a", DT))  # a straggler from the dead one changes nothing
    assert tp.update(DT) is not None and tp.in_use == "b"
    assert tp.alive_names() == ["b"]
    tp.set_alive("a", True)
    tp.observe("a", target("a", 2 * DT))
    tp.observe("b", target("b", 2 * DT))
    tp.update(2 * DT)
    assert tp.in_use == "a" and tp.alive_names() == ["a", "b"]


def test_fuse_combines_trackers_weighted_by_their_noise():
    from services.planner.trackers import Noise

    tp = TrackerPolicy(Policy.parse("fuse"), noise={"good": Noise(0.01, 0.01, 0.05), "poor": Noise(0.10, 0.10, 0.5)})
    for i in range(60):
        t = i * DT
        tp.observe("good", target("good", t, distance=0.40))
        tp.observe("poor", target("poor", t, distance=0.60))
        leader = tp.update(t)
    assert set(leader.trackers) == {"good", "poor"}
    assert 0.40 < leader.distance_m < 0.42  # 100x the weight on "good"
    # one of them goes: the estimate carries on from the other without a jump
    before = leader.distance_m
    for i in range(60, 63):
        t = i * DT
        tp.observe("good", target("good", t, distance=0.40))
        leader = tp.update(t)
    assert abs(leader.distance_m - before) < 0.01


def test_filter_gives_the_gap_rate_and_holds_through_a_short_dropout():
    tp = TrackerPolicy(Policy.parse("prefer=a"))
    for i in range(45):
        t = i * DT
        tp.observe("a", target("a", t, distance=0.8 - 0.2 * t))  # closing at 0.2 m/s
        leader = tp.update(t)
    assert leader.distance_rate_mps == pytest.approx(-0.2, abs=0.03)
    t = 45 * DT
    tp.observe("a", target("a", t, found=False))
    assert tp.update(t) is not None  # held for hold_s
    t += tp.hold_s + DT
    tp.observe("a", target("a", t, found=False))
    assert tp.update(t) is None


def test_kf_wraps_angles():
    kf = KF1D(1.0, angular=True)
    kf.update(math.pi - 0.05, 0.05)
    kf.update(-math.pi + 0.05, 0.05)
    assert abs(abs(kf.x[0]) - math.pi) < 0.06
