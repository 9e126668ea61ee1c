"""Every transition of the declarative state table, driven through the planner core by inputs."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest

from services.planner import params as planner_params
from services.planner import state_machine as sm
from services.planner.core import Planner
from services.planner.turns import LEFT, RIGHT, STRAIGHT
from shared import schema
from tests.planner_scenario import CAMERA_FORWARD

DT = 1.0 / 30.0


class Rig:
    """Scripted inputs at 30 Hz: a lane, a stop line fixed on the ground, one tracker, and a detector's
    sightings of a duckie standing on the ground (``obstacle_at``)."""

    def __init__(self, *sets: str):
        # The obstacle check is opt-in (defaults.yaml); the rig turns it on so that its table rows are covered.
        self.params = planner_params.load(sets=("obstacles.enabled=true", *sets))
        self.p = Planner(self.params, "prefer=aruco", camera_forward_m=CAMERA_FORWARD)
        self.t = 0.0
        self.seq = 0
        self.lane_valid = True
        self.tracker_on = True
        self.leader_at: float | None = 0.45  # leader's odometry distance along the lane; None = not seen
        self.leader_speed = 0.2
        self.stop_at: float | None = None  # odometry distance of the stop line
        self.obstacle_at: tuple[float, float] | None = None  # a duckie: (odometry distance along the lane, left)
        self.detector_on = True  # the detector publishes its sightings every frame
        self.history: list[tuple[str, str, str]] = []

    def place_leader(self, gap: float, speed: float) -> None:
        self.leader_at, self.leader_speed = self.p.odom.distance + gap, speed

    def frame(self) -> None:
        stop = None
        if self.stop_at is not None:
            ahead = self.stop_at - self.p.odom.distance - CAMERA_FORWARD
            if 0.12 <= ahead <= 0.8:
                stop = ahead
        lane = schema.LaneEstimate(seq=self.seq, stamp=self.t, valid=self.lane_valid, confidence=0.9,
                                   stop_line_distance_m=stop)
        targets = []
        if self.leader_at is not None:
            self.leader_at += self.leader_speed * DT
        if self.tracker_on:
            found = self.leader_at is not None
            gap = max(0.0, self.leader_at - self.p.odom.distance) if found else 0.0
            targets.append(("aruco", schema.Target(seq=self.seq, stamp=self.t, tracker="aruco", found=found,
                                                   distance_m=gap, confidence=0.9 if found else 0.0)))
        if self.detector_on:
            self.p.observe_sightings("dolo", self.sightings())
        self.cmd, self.state = self.p.step(lane, targets)
        self.history += self.p.fired
        self.t += DT
        self.seq += 1

    def place_obstacle(self, ahead: float, left: float = 0.0) -> None:
        """A duckie ``ahead`` m in front of the camera, ``left`` of it."""
        self.obstacle_at = (self.p.odom.distance + CAMERA_FORWARD + ahead, left)

    def sightings(self) -> schema.Sightings:
        objects = []
        if self.obstacle_at is not None:
            x = self.obstacle_at[0] - self.p.odom.distance - CAMERA_FORWARD
            y = self.obstacle_at[1]
            if 0.05 < x < 1.5:  # in the camera's view
                box = schema.Box(x0=300, y0=300, x1=340, y1=340)
                objects.append(schema.Sighting(label="duckie", score=0.9, box=box, distance_m=math.hypot(x, y),
                                               bearing_rad=math.atan2(y, x), x_m=x, y_m=y))
        return schema.Sightings(seq=self.seq, stamp=self.t, tracker="dolo", objects=objects)

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / DT)):
            self.frame()

    def until(self, transition: tuple[str, str, str], seconds: float = 12.0) -> None:
        start = len(self.history)
        for _ in range(round(seconds / DT)):
            self.frame()
            if transition in self.history[start:]:
                return
        raise AssertionError(f"{transition} did not happen; fired: {self.history[start:]}")


def drive_to(state: str, event: str) -> Rig:
    # With the leader in view its trail steers us through a lane gap; lost means nothing to steer by.
    # Stopped, nothing is driven: a leader lost then is lost only once the search has used up its distance
    # before (none here).
    sets = {sm.EV_LANE_LOST: ("trail.enabled=false",),
            sm.EV_LEADER_LOST: ("leader.search_m=0.0",) if state == sm.STOPPED else ()}.get(event, ())
    rig = Rig(*sets)
    rig.run(1.0)
    assert rig.p.fsm.state == sm.FOLLOWING
    if state == sm.FOLLOWING:
        return rig
    if state == sm.MOVING_IN_LANE:
        rig.leader_at = None
        rig.until((sm.FOLLOWING, sm.EV_LEADER_UNSEEN, sm.MOVING_IN_LANE))
        return rig
    if state == sm.APPROACHING_INTERSECTION:
        rig.stop_at = rig.p.odom.distance + 0.5
        rig.until((sm.FOLLOWING, sm.EV_STOP_LINE_NEAR, sm.APPROACHING_INTERSECTION))
        return rig
    if state in sm.MANOEUVRES:
        action = {sm.TURNING_LEFT: LEFT, sm.TURNING_RIGHT: RIGHT, sm.GOING_STRAIGHT: STRAIGHT}[state]
        rig.p.queue.push(action)  # as if the leader had been seen doing it
        rig.stop_at = rig.p.odom.distance + 0.5
        rig.until((sm.WAITING_AT_STOP_LINE, sm.AT_STOP_LINE[action], state))
        rig.run(0.2)
        return rig
    if state == sm.WAITING_AT_STOP_LINE:
        rig.leader_at = None  # gone before the line: no sign of its manoeuvre there, so it waits
        rig.run(1.5)
        rig.stop_at = rig.p.odom.distance + 0.5
        rig.until((sm.APPROACHING_INTERSECTION, sm.EV_REACHED_STOP_LINE, sm.WAITING_AT_STOP_LINE))
        return rig
    if state == sm.STOPPED:
        if event in (sm.EV_RESUME_LEFT, sm.EV_RESUME_RIGHT, sm.EV_RESUME_STRAIGHT):
            turning = {sm.EV_RESUME_LEFT: sm.TURNING_LEFT, sm.EV_RESUME_RIGHT: sm.TURNING_RIGHT,
                       sm.EV_RESUME_STRAIGHT: sm.GOING_STRAIGHT}[event]
            rig = drive_to(turning, "")
            rig.place_leader(0.2, 0.0)
            rig.until((turning, sm.EV_LEADER_TOO_CLOSE, sm.STOPPED))
            return rig
        if event == sm.EV_LEADER_TOO_CLOSE:
            rig.tracker_on = False
            rig.until((sm.FOLLOWING, sm.EV_INPUTS_STALE, sm.STOPPED))
            return rig
        rig.place_leader(0.2, 0.0)
        rig.until((sm.FOLLOWING, sm.EV_LEADER_TOO_CLOSE, sm.STOPPED))
        return rig
    raise AssertionError(state)


def cause(rig: Rig, event: str) -> None:
    """Change the inputs so that ``event`` happens."""
    if event == sm.EV_INPUTS_STALE:
        rig.tracker_on = False
    elif event == sm.EV_LANE_LOST:
        rig.lane_valid = False  # and no trail to steer by: see drive_to
    elif event == sm.EV_LEADER_TOO_CLOSE:
        rig.tracker_on = True
        rig.place_leader(0.2, 0.0)
    elif event == sm.EV_OBSTACLE_AHEAD:
        rig.place_obstacle(0.3)
        if rig.p.fsm.state == sm.STOPPED:  # stopped for the leader: the duckie is seen, then the leader leaves
            rig.run(0.2)
            rig.place_leader(0.45, 0.2)
    elif event in (sm.EV_LEADER_LOST, sm.EV_LEADER_UNSEEN):
        rig.leader_at = None
    elif event in (sm.EV_ALL_CLEAR, sm.EV_RESUME_LEFT, sm.EV_RESUME_RIGHT, sm.EV_RESUME_STRAIGHT, sm.EV_LEADER_SEEN):
        rig.tracker_on = True
        rig.place_leader(0.45, 0.2)
    elif event == sm.EV_STOP_LINE_NEAR:
        rig.stop_at = rig.p.odom.distance + 0.5
    elif event == sm.EV_STOP_LINE_FORGOTTEN:
        rig.stop_at = None  # the line 0.5 m ahead is seen no more: something red, not paint
    elif event in sm.AT_STOP_LINE.values():
        action = {v: k for k, v in sm.AT_STOP_LINE.items()}[event]
        assert rig.p.queue.items() == [], "the approach must not have queued anything by itself"
        rig.p.queue.push(action)
    elif event in (sm.EV_MANOEUVRE_DONE, sm.EV_REACHED_STOP_LINE):
        pass  # keep driving: the path ends by itself, the line comes
    else:
        raise AssertionError(f"no recipe for {event}")


ROWS = sorted(sm.transitions().items())


@pytest.mark.parametrize("key", [k for k, _ in ROWS], ids=[f"{s}-{e}" for (s, e), _ in ROWS])
def test_every_transition_happens_from_its_inputs(key):
    src, event = key
    dst = sm.transitions()[key].dst
    rig = drive_to(src, event)
    assert rig.p.fsm.state == src
    cause(rig, event)
    rig.until((src, event, dst))
    if dst == sm.STOPPED:
        assert rig.p.fsm.reason == sm.STOP_REASON[event] or rig.p.fsm.state != sm.STOPPED
        assert rig.cmd.linear_mps == 0.0 or rig.p.fsm.state != sm.STOPPED


def test_table_is_consistent():
    names = {name for name in sm.STATES}
    for row in sm.TABLE:
        assert set(row.src) <= names and row.dst in names and row.event in sm.EVENTS
    # every state can be left and every state but the initial one can be reached
    assert {s for (s, _e) in sm.transitions()} == names
    assert {row.dst for row in sm.TABLE} | {sm.INITIAL} == names
    # every stop reason named in the brief exists
    assert {sm.LEADER_TOO_CLOSE, sm.LEADER_LOST, sm.INPUTS_STALE, sm.OBSTACLE_AHEAD} <= set(sm.STOP_REASON.values())


@pytest.mark.parametrize("state,event", list(itertools.product(sm.STATES, sm.EVENTS)))
def test_events_without_a_row_change_nothing(state, event):
    machine = sm.StateMachine(state)
    fired = machine.offer({event})
    if (state, event) in sm.transitions():
        assert machine.state == sm.transitions()[(state, event)].dst
    else:
        assert fired is None and machine.state == state


def test_safety_events_outrank_the_rest():
    machine = sm.StateMachine(sm.APPROACHING_INTERSECTION)
    machine.offer({sm.EV_AT_STOP_LINE_LEFT, sm.EV_LEADER_TOO_CLOSE, sm.EV_INPUTS_STALE})
    assert (machine.state, machine.reason) == (sm.STOPPED, sm.INPUTS_STALE)


def test_stopped_commands_zero_and_stale_trackers_stop_within_the_watchdog_time():
    rig = drive_to(sm.FOLLOWING, "")
    assert rig.cmd.linear_mps > 0
    rig.tracker_on = False
    frames = 0
    while rig.p.fsm.state != sm.STOPPED:
        rig.frame()
        frames += 1
    assert frames * DT <= rig.params.watchdog.stale_s + 2 * DT
    assert rig.p.fsm.reason == sm.INPUTS_STALE
    assert (rig.cmd.linear_mps, rig.cmd.angular_radps) == (0.0, 0.0)


def test_lane_watchdog_from_the_node_stops_and_lane_frames_resume():
    rig = drive_to(sm.FOLLOWING, "")
    cmd, state = rig.p.inputs_stale()
    assert (cmd.linear_mps, state.state, state.reason) == (0.0, sm.STOPPED, sm.INPUTS_STALE)
    rig.run(0.1)
    assert rig.p.fsm.state == sm.FOLLOWING


def test_readme_table_is_generated_from_the_table():
    readme = (Path(__file__).resolve().parent.parent / "services/planner/README.md").read_text()
    assert sm.markdown_table() in readme, "regenerate: python -m services.planner.state_machine"


def test_a_stop_line_that_is_not_seen_again_while_it_should_be_is_dropped():
    rig = Rig()
    rig.run(1.0)
    assert rig.p.fsm.state == sm.FOLLOWING
    rig.stop_at = rig.p.odom.distance + 0.8  # something red 0.8 m ahead, seen for a few frames
    rig.run(0.2)
    assert rig.p.stop_line_remaining() is not None  # confirmed: three sightings
    rig.stop_at = None  # ... and never seen again
    rig.run(1.5)  # it would have been reached by now
    assert rig.p.stop_line_remaining() is None
    assert not any(dst in sm.MANOEUVRES or dst == sm.APPROACHING_INTERSECTION for _, _, dst in rig.history)


def test_a_real_stop_line_is_kept_after_it_leaves_the_view_and_is_taken():
    rig = drive_to(sm.GOING_STRAIGHT, "")  # seen from 0.8 m down to the camera's near edge, then counted down
    assert rig.p.fsm.state == sm.GOING_STRAIGHT


def test_a_leader_out_of_view_is_searched_for_at_the_search_speed_for_the_search_distance_then_a_stop():
    rig = Rig()
    rig.run(1.0)
    assert rig.p.fsm.state == sm.FOLLOWING
    rig.leader_at = None  # gone from view, in the lane
    start, speeds = rig.p.odom.distance, []
    for _ in range(round(20 / DT)):
        rig.frame()
        speeds.append(rig.cmd.linear_mps)
        if rig.p.fsm.state == sm.STOPPED:
            break
    lp = rig.params.leader
    assert (rig.p.fsm.state, rig.p.fsm.reason) == (sm.STOPPED, sm.LEADER_LOST)
    # once the filtered leader is gone (hold_s) and lost_s is over, no faster than the search speed
    searching_from = round((rig.params.trackers.hold_s + lp.lost_s + 0.2) / DT)
    assert max(speeds[searching_from:-1]) <= lp.search_mps + 1e-9 < max(speeds[:searching_from])
    driven = rig.p.odom.distance - start
    assert lp.search_m < driven < lp.search_m + 0.15, driven  # not stopped at lost_s (3 s: 0.6 m at cruise)


def test_stopped_too_close_as_the_leader_turns_out_of_view_the_follower_goes_on_and_takes_its_turn():
    # regress_4way_adam with DOLO: a false "too close" at the approach; meanwhile the leader turned RIGHT and
    # drove out of view. The follower, its RIGHT queued, must go to the line and take it, not stop for good.
    rig = Rig()
    rig.run(1.0)
    rig.p.queue.push(RIGHT)  # as the manoeuvre detector would have seen it
    rig.stop_at = rig.p.odom.distance + 0.75
    rig.place_leader(0.2, 0.0)
    rig.until((sm.FOLLOWING, sm.EV_LEADER_TOO_CLOSE, sm.STOPPED))
    rig.run(0.5)
    rig.leader_at = None
    rig.until((sm.WAITING_AT_STOP_LINE, sm.EV_AT_STOP_LINE_RIGHT, sm.TURNING_RIGHT), seconds=15)
    assert (sm.STOPPED, sm.EV_ALL_CLEAR, sm.MOVING_IN_LANE) in rig.history
    assert not any(event == sm.EV_LEADER_LOST for _, event, _ in rig.history)


def test_at_the_line_with_no_sign_of_the_leaders_manoeuvre_it_waits_and_goes_the_way_the_leader_shows():
    # The leader paused out of view; it comes back into view beyond the line while we stand there, turning
    # LEFT: we go LEFT, not the default (STRAIGHT) that the old rule took at once.
    rig = drive_to(sm.WAITING_AT_STOP_LINE, "")
    line_at = rig.stop_at
    rig.run(1.0)
    assert rig.p.fsm.state == sm.WAITING_AT_STOP_LINE and rig.cmd.linear_mps == 0.0
    assert rig.p.queue.items() == [] and rig.p.defaults_used == 0
    # Back in view just past the line, heading off to the left: samples from its own pose through the detector.
    from shared.odometry import Pose

    pose = rig.p.odom.pose
    for k in range(12):
        heading = math.radians(8 * k)
        along, left = 0.05 + 0.03 * k, 0.01 * k * k / 4
        x = line_at - rig.p.odom.distance + along - CAMERA_FORWARD
        rig.p.detector.observe_leader(rig.t, Pose(pose.x, pose.y, pose.theta), math.hypot(x, left),
                                      math.atan2(left, x), heading)
        rig.frame()
    assert (sm.WAITING_AT_STOP_LINE, sm.EV_AT_STOP_LINE_LEFT, sm.TURNING_LEFT) in rig.history
    assert rig.p.defaults_used == 0


def test_at_the_line_with_no_sign_at_all_the_wait_is_bounded_and_the_guess_counted():
    rig = drive_to(sm.WAITING_AT_STOP_LINE, "")
    waited_from = rig.t
    rig.until((sm.WAITING_AT_STOP_LINE, sm.EV_AT_STOP_LINE_STRAIGHT, sm.GOING_STRAIGHT), seconds=6.0)
    assert rig.t - waited_from == pytest.approx(rig.params.intersection.wait_s, abs=0.1)
    assert rig.p.defaults_used == 1 and rig.state.guesses == 1


def test_the_rules_pause_at_the_line_holds_even_with_the_turn_known():
    rig = Rig("intersection.pause_s=1.0")
    rig.run(1.0)
    rig.p.queue.push(RIGHT)
    rig.stop_at = rig.p.odom.distance + 0.5
    rig.until((sm.APPROACHING_INTERSECTION, sm.EV_REACHED_STOP_LINE, sm.WAITING_AT_STOP_LINE))
    arrived = rig.t
    rig.until((sm.WAITING_AT_STOP_LINE, sm.EV_AT_STOP_LINE_RIGHT, sm.TURNING_RIGHT), seconds=3.0)
    # The pause is served at rest (the rules' full stop): from arriving, the robot's lag to a stop (its dead
    # time, then its speed lag down to intersection.rest_mps: about 0.6 s), then the 1 s.
    assert 1.0 + 0.4 < rig.t - arrived < 1.0 + 0.8


@pytest.mark.parametrize("at_a_line", [False, True])
def test_a_leader_lost_standing_is_held_to_in_the_lane_but_not_at_an_intersection(at_a_line):
    # In the lane a leader last seen standing may be parked side on out of ArUco's view: we stay behind where
    # it stood. At an intersection it is crossing: regress_4way_adam seed 11, the leader moved off from its
    # line and out of view within the trail's half second of speed, and the hold kept the follower 1 s at
    # its own line with its turn known.
    rig = Rig()
    rig.run(1.0)
    rig.place_leader(0.5, 0.0)
    if at_a_line:
        rig.stop_at = rig.p.odom.distance + 0.6  # a stop line in view, between us and the leader
    rig.run(1.0)
    rig.leader_at = None
    rig.run(rig.params.trackers.hold_s + 0.1)
    held = rig.p._standing_leader_gap(rig.t, rig.p.odom.pose)
    assert (held is None) == at_a_line
    if not at_a_line:
        assert 0.3 < held < 0.5 and rig.cmd.linear_mps < 0.05  # the gap along its trail: we stay put


def test_the_search_gives_up_once_the_lane_is_lost_and_stays_given_up_until_the_leader_is_seen():
    # regress_4way_adam with DOLO: the search drove on past a bend it did not see, off the road, into a barrier.
    rig = Rig("trail.enabled=false")  # no trail to steer by: only the lane
    rig.run(1.0)
    rig.leader_at = None
    rig.run(rig.params.trackers.hold_s + rig.params.leader.lost_s + 0.5)  # searching now
    assert rig.p.fsm.state == sm.MOVING_IN_LANE and rig.cmd.linear_mps > 0
    rig.lane_valid = False  # off the lane
    rig.until((sm.MOVING_IN_LANE, sm.EV_LANE_LOST, sm.STOPPED), seconds=2.0)
    rig.lane_valid = True  # false lines come and go off the road: that is no reason to search on
    rig.run(2.0)
    assert (rig.p.fsm.state, rig.p.fsm.reason) == (sm.STOPPED, sm.LEADER_LOST)
    rig.place_leader(0.45, 0.2)
    rig.until((sm.STOPPED, sm.EV_ALL_CLEAR, sm.MOVING_IN_LANE), seconds=2.0)
