"""The obstacle check: a duckie in our lane close ahead stops the planner; it goes on once the duckie has gone.

Driven through the core on messages alone (tests/test_planner_states.py's Rig: lane, leader, a detector's
Sightings at 30 Hz), no bus and no sim.
"""

from __future__ import annotations

import math

from services.planner import state_machine as sm
from services.planner.obstacle_watch import ObstacleWatch, path_offset
from shared import schema
from tests.test_planner_states import DT, Rig

OTHER_LANE = 0.234  # the oncoming lane's centre, left of ours (two lane offsets of 0.117 m)


def sighting(x: float, y: float = 0.0, label: str = "duckie", is_leader: bool = False) -> schema.Sighting:
    return schema.Sighting(label=label, score=0.9, box=schema.Box(x0=300, y0=300, x1=340, y1=340),
                           distance_m=math.hypot(x, y), bearing_rad=math.atan2(y, x), x_m=x, y_m=y,
                           is_leader=is_leader)


def following(*sets: str) -> Rig:
    rig = Rig(*sets)
    rig.run(1.0)
    assert rig.p.fsm.state == sm.FOLLOWING
    return rig


def frames(rig: Rig, n: int, *objects: schema.Sighting, age_s: float = 0.0) -> None:
    """``n`` frames whose detector sees ``objects`` where they are given (relative to the camera, every frame)."""
    rig.detector_on = False
    for _ in range(n):
        rig.p.observe_sightings("dolo", schema.Sightings(seq=rig.seq, stamp=max(0.0, rig.t - age_s), tracker="dolo",
                                                         objects=list(objects)))
        rig.frame()


def test_a_duckie_in_our_lane_ahead_stops_us_before_it():
    rig = following()
    rig.place_obstacle(0.8)  # on the ground, 0.8 m ahead of the camera: we drive up to it
    rig.until((sm.FOLLOWING, sm.EV_OBSTACLE_AHEAD, sm.STOPPED), seconds=6.0)
    assert (rig.state.state, rig.state.reason) == (sm.STOPPED, sm.OBSTACLE_AHEAD)
    assert rig.cmd.linear_mps == 0.0
    rig.run(2.0)  # it stays: the duckie does not go away
    assert (rig.p.fsm.state, rig.p.fsm.reason) == (sm.STOPPED, sm.OBSTACLE_AHEAD)
    ahead = rig.obstacle_at[0] - rig.p.odom.distance - rig.p.camera_forward_m
    # Stopped at stop_m less what a few frames of confirmation and the robot's response roll on (odometry).
    assert 0.15 < ahead <= rig.params.obstacles.stop_m


def test_driving_past_a_duckie_in_the_other_lane_does_not_stop_us():
    rig = following()
    rig.place_obstacle(0.2, left=OTHER_LANE)
    rig.run(3.0)
    assert rig.p.fsm.state == sm.FOLLOWING and sm.EV_OBSTACLE_AHEAD not in {e for _, e, _ in rig.history}


def test_a_duckie_in_the_other_lane_or_beyond_the_stop_distance_does_not_stop_us():
    rig = following()
    stop_m = rig.params.obstacles.stop_m
    frames(rig, 30, sighting(0.25, OTHER_LANE), sighting(0.25, -OTHER_LANE), sighting(stop_m + 0.05, 0.0))
    assert rig.p.fsm.state == sm.FOLLOWING


def test_the_leader_is_never_an_obstacle_and_another_duckiebot_only_dead_ahead_and_near():
    rig = following()
    assert rig.params.obstacles.robots and rig.params.obstacles.robot_stop_m == 0.35
    # The leader, 0.3 m ahead (the gap keeps it; too close is the gap's stop), and other robots that are
    # not in our way: 0.10 m to the side (a parked one the route passes), or farther than robot_stop_m.
    frames(rig, 30, sighting(0.3, 0.0, label="duckiebot", is_leader=True), sighting(0.3, -0.10, label="duckiebot"),
           sighting(0.45, 0.0, label="duckiebot"))
    assert rig.p.fsm.state == sm.FOLLOWING
    # loop_dyn_duckiebots: a robot dead ahead at 0.3 m that the tracker has not kept as the leader stops us.
    frames(rig, 5, sighting(0.3, 0.02, label="duckiebot"))
    assert (rig.p.fsm.state, rig.p.fsm.reason) == (sm.STOPPED, sm.OBSTACLE_AHEAD)
    rig = following("obstacles.robots=false")
    frames(rig, 30, sighting(0.3, 0.02, label="duckiebot"))
    assert rig.p.fsm.state == sm.FOLLOWING
    rig = following("obstacles.labels=[duckie, duckiebot]")  # duckiebots in the duckie check: its 0.40 m
    frames(rig, 5, sighting(0.38, 0.05, label="duckiebot"))
    assert (rig.p.fsm.state, rig.p.fsm.reason) == (sm.STOPPED, sm.OBSTACLE_AHEAD)


def test_one_or_two_frames_alone_are_a_false_alarm():
    rig = following()
    assert rig.params.obstacles.min_frames == 3
    frames(rig, 2, sighting(0.3))
    frames(rig, 30)  # nothing after
    assert rig.p.fsm.state == sm.FOLLOWING
    # Two more, apart from the first two by more than the staleness: still not three fresh frames.
    frames(rig, 1, sighting(0.3))
    frames(rig, round(rig.params.obstacles.stale_s / DT) + 1)
    frames(rig, 1, sighting(0.3))
    assert rig.p.fsm.state == sm.FOLLOWING


def test_stale_sightings_are_not_used():
    rig = following()
    frames(rig, 10, sighting(0.3), age_s=0.5)
    assert rig.p.fsm.state == sm.FOLLOWING


def test_it_goes_on_once_the_duckie_has_gone_for_the_hold_time():
    rig = following()
    frames(rig, 5, sighting(0.3))
    assert (rig.p.fsm.state, rig.p.fsm.reason) == (sm.STOPPED, sm.OBSTACLE_AHEAD)
    clear_s = rig.params.obstacles.clear_s
    frames(rig, round(0.8 * clear_s / DT))  # gone, but not for long enough
    assert rig.p.fsm.state == sm.STOPPED
    frames(rig, 1, sighting(0.3))  # seen once more: the hold starts again
    frames(rig, round(0.8 * clear_s / DT))
    assert rig.p.fsm.state == sm.STOPPED
    frames(rig, round(0.4 * clear_s / DT))
    assert rig.p.fsm.state in (sm.MOVING_IN_LANE, sm.FOLLOWING)
    assert (sm.STOPPED, sm.EV_ALL_CLEAR, sm.MOVING_IN_LANE) in rig.history
    rig.run(0.5)
    assert rig.p.fsm.state == sm.FOLLOWING and rig.cmd.linear_mps > 0


def test_a_detector_that_falls_silent_keeps_the_stop():
    rig = following()
    frames(rig, 5, sighting(0.3))
    rig.detector_on = False
    rig.run(3 * rig.params.obstacles.clear_s)  # no sightings at all: not seeing is not "all clear"
    assert (rig.p.fsm.state, rig.p.fsm.reason) == (sm.STOPPED, sm.OBSTACLE_AHEAD)
    frames(rig, round(1.2 * rig.params.obstacles.clear_s / DT))  # frames again, with nothing in them
    assert rig.p.fsm.state != sm.STOPPED


def test_an_obstacle_inside_the_intersection_stops_the_turn_and_it_resumes_the_same_path():
    rig = following()
    rig.p.queue.push("LEFT")
    rig.stop_at = rig.p.odom.distance + 0.5
    rig.until((sm.WAITING_AT_STOP_LINE, sm.EV_AT_STOP_LINE_LEFT, sm.TURNING_LEFT))
    rig.leader_at = None  # the leader gone round the corner: no other reason to stop
    rig.p.trail.points.clear()  # and its trail with it: the corridor is our own arc (the trail's: other tests)
    frames(rig, 1)
    # On the arc we are turning along (the corridor bends with our curvature, which grows as the turn
    # begins: the sighting is put on it each frame), 0.3 m ahead.
    watch = rig.p.obstacles.watches[0]  # the duckie check
    for _ in range(4):
        on_path = path_offset(0.3 + watch.camera_forward_m, watch.curvature)
        assert on_path is not None and on_path > 0.02, "turning left"
        frames(rig, 1, sighting(0.3, on_path))
    assert (rig.p.fsm.state, rig.p.fsm.reason) == (sm.STOPPED, sm.OBSTACLE_AHEAD)
    frames(rig, round(1.2 * rig.params.obstacles.clear_s / DT))
    assert (sm.STOPPED, sm.EV_RESUME_LEFT, sm.TURNING_LEFT) in rig.history


def test_disabled_does_nothing():
    rig = following("obstacles.enabled=false")
    frames(rig, 30, sighting(0.2))
    assert rig.p.fsm.state == sm.FOLLOWING
    assert sm.EV_OBSTACLE_AHEAD not in {e for _, e, _ in rig.history}


def test_the_corridor_bends_with_our_own_curvature():
    from services.planner.params import load

    watch = ObstacleWatch(load().obstacles)
    beside = schema.Sighting(label="duckie", score=0.9, box=schema.Box(x0=0, y0=0, x1=5, y1=5), distance_m=0.36,
                             bearing_rad=0.14, x_m=0.35, y_m=0.05)
    assert watch.is_obstacle(beside), "straight ahead, 5 cm left: in our corridor"
    watch.drive(0.2, -1.0)  # a right curve of radius 0.2 m: at 0.35 m ahead the path is far to the right
    assert not watch.is_obstacle(beside)
    on_the_curve = path_offset(0.35, -2.5)  # radius 0.4 m
    assert on_the_curve is not None and on_the_curve < -0.15
    inside = schema.Sighting(label="duckie", score=0.9, box=schema.Box(x0=0, y0=0, x1=5, y1=5), distance_m=0.25,
                             bearing_rad=-0.5, x_m=0.18, y_m=path_offset(0.18, -5.0))
    assert watch.is_obstacle(inside), "on the arc we drive"
    watch.drive(0.0, 0.0)  # standing still keeps the curvature we stopped with
    assert watch.curvature == -5.0
    assert path_offset(0.5, 5.0) is None  # a tight arc never reaches that far ahead


def test_where_the_leaders_trail_runs_past_an_object_the_trail_is_the_corridor():
    from services.planner.params import load
    from services.planner.trail import _Point
    from shared.odometry import Pose

    watch = ObstacleWatch(load(sets=["obstacles.enabled=true"]).obstacles)
    here = Pose(1.0, 2.0, math.pi / 2)  # the trail is in the odometry frame: seen from here, x ahead is +y there

    def trail(points):
        return [_Point(0.0, here.x - y, here.y + x) for x, y in points]

    ahead = sighting(0.35, 0.05)
    # The leader veered left in front of it (15 cm left of it where it stands): not on our way.
    veer = [(0.05 + 0.01 * i, 0.008 * i) for i in range(60)]
    watch.follow_path(trail(veer), here)
    assert max(x for x, _ in veer) > 0.35 and not watch.is_obstacle(ahead)
    # The leader drove straight through where it stands: it is.
    watch.follow_path(trail([(0.05 + 0.01 * i, 0.04) for i in range(60)]), here)
    assert watch.is_obstacle(ahead)
    # A trail that ends before the object says nothing about it: the arc of our curvature decides.
    watch.follow_path(trail([(0.05 + 0.01 * i, 0.3) for i in range(10)]), here)
    assert watch.is_obstacle(ahead)
