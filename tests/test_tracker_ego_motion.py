"""Our own motion from our commands (shared/ego_motion.py), and the association using it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from services.tracker.association import AssociationParams, Candidate, LeaderAssociation
from services.tracker.estimator import Estimate
from services.tracker.node import FrameTracker
from shared import schema
from shared.contract import RobotResponse
from shared.ego_motion import CameraMotion, EgoMotion, EgoMotionParams
from tests.test_tracker_dolo import robot, seen_for_a_lock

DATA = Path(__file__).parent / "data"
DT = 1.0 / 30.0
INSTANT = RobotResponse(0.0, 0.0, 0.0)  # the command done at once: motions in closed form


def drive(ego: EgoMotion, v: float, w: float, frames: int, t0: float = 0.0) -> list:
    """The motion of each frame, the same command sent with each (as the planner answers every frame)."""
    motions = []
    for k in range(frames + 1):
        ego.on_command(v, w, wall_time=t0 + k * DT)
        motions.append(ego.step(t0 + k * DT, wall_time=t0 + k * DT))
    return motions


def total(motions: list[CameraMotion]) -> CameraMotion:
    """The motions chained: where the camera ended up in its first frame."""
    x = y = th = 0.0
    for m in motions:
        c, s = math.cos(th), math.sin(th)
        x, y, th = x + c * m.x - s * m.y, y + s * m.x + c * m.y, th + m.theta
    return CameraMotion(x, y, th)


def test_no_motion_before_a_command_and_on_the_first_frame():
    ego = EgoMotion()
    assert ego.step(0.0, 0.0) is None and ego.step(DT, DT) is None  # nothing heard yet
    ego.on_command(0.2, 0.0, wall_time=DT)
    assert ego.step(2 * DT, 2 * DT) is not None


def test_straight_and_turning_in_closed_form_without_a_response_lag():
    ego = EgoMotion(EgoMotionParams(camera_forward_m=0.0), response=INSTANT)
    moved = total(drive(ego, 0.3, 0.0, 30)[1:])
    assert moved.x == pytest.approx(0.3, abs=1e-9) and moved.y == pytest.approx(0.0, abs=1e-9)
    ego = EgoMotion(EgoMotionParams(camera_forward_m=0.0), response=INSTANT)
    turned = total(drive(ego, 0.2, 2.0, 30)[1:])  # one second on a circle of 0.1 m
    assert turned.theta == pytest.approx(2.0, abs=1e-9)
    assert (turned.x, turned.y) == pytest.approx((0.1 * math.sin(2.0), 0.1 * (1 - math.cos(2.0))), abs=1e-9)


def test_a_camera_ahead_of_the_axle_swings_sideways_when_we_turn_on_the_spot():
    ego = EgoMotion(EgoMotionParams(camera_forward_m=0.066), response=INSTANT)
    turned = total(drive(ego, 0.0, math.pi / 2, 30)[1:])
    assert turned.theta == pytest.approx(math.pi / 2, abs=1e-9)
    assert (turned.x, turned.y) == pytest.approx((-0.066, 0.066), abs=1e-9)


def test_the_robots_response_delays_the_motion():
    lagged = total(drive(EgoMotion(), 0.3, 0.0, 6)[1:])  # 0.2 s: the 0.15 s dead time and a lag
    assert 0.0 < lagged.x < 0.3 * 6 * DT * 0.5


def test_a_stale_command_a_stall_or_time_going_back_give_no_motion():
    ego = EgoMotion(EgoMotionParams(stale_s=0.5, max_step_s=0.5))
    drive(ego, 0.2, 0.0, 3)
    assert ego.step(4 * DT, wall_time=4 * DT + 0.6) is None  # the planner went quiet
    ego.on_command(0.2, 0.0, wall_time=10.0)
    assert ego.step(5 * DT, wall_time=10.0) is not None
    assert ego.step(5 * DT + 0.8, wall_time=10.0) is None  # 0.8 s between frames: a stall
    assert ego.step(0.0, wall_time=10.0) is None  # a new episode


def test_a_nan_command_is_not_taken():
    ego = EgoMotion()
    ego.on_command(float("nan"), 0.0, wall_time=0.0)
    ego.step(0.0, 0.0)
    assert ego.step(DT, DT) is None


def test_a_point_on_the_ground_moves_against_our_motion():
    m = CameraMotion(0.1, 0.0, math.pi / 2)  # forward 0.1 m, then a quarter turn left
    assert m.point(np.array([0.5, 0.0])) == pytest.approx(np.array([0.0, -0.4]))
    assert m.vector(np.array([0.2, 0.0])) == pytest.approx(np.array([0.0, -0.2]))


# --- the association with our motion ---------------------------------------------------


def test_a_leader_kept_through_our_turn_that_the_camera_frame_prediction_loses():
    # The leader stops 0.5 m ahead, out of view for 0.3 s while we turn 1 rad left on the spot: it is
    # then 0.48 m from where it was in the image, beyond the old gate (0.2 + 0.8 x 0.3 = 0.44 m).
    turn = CameraMotion(0.0, 0.0, 1.0 / 9)
    for motion in (None, turn):
        assoc = LeaderAssociation()
        seen_for_a_lock(assoc, [robot(0.5, 0.0)], 0.0, motion)
        for k in range(1, 10):
            assoc.update([], k * DT, motion)
        seen = np.array([0.5 * math.cos(-1.0), 0.5 * math.sin(-1.0)])
        decision = assoc.update([robot(*seen)], 10 * DT, motion)
        assert (decision.index == 0) == (motion is not None), motion


def _replayed(frames: list[dict], camera_forward_m: float, use_motion: bool,
              params: AssociationParams = AssociationParams()) -> list[tuple[int, bool]]:
    """(seq, whether the one chosen is the true leader) for every frame where the association chose one."""
    assoc = LeaderAssociation(params)
    ego = EgoMotion(EgoMotionParams(camera_forward_m=camera_forward_m))
    chosen = []
    for frame in frames:
        if frame["command"] is not None:
            ego.on_command(*frame["command"])
        motion = ego.step(frame["stamp"], frame["wall_time"])
        robots = frame["robots"]
        candidates = [Candidate(np.array([r["x_m"], r["y_m"]]), np.array(r["box"]), None, r["score"]) for r in robots]
        decision = assoc.update(candidates, frame["stamp"], motion if use_motion else None)
        if decision.index is not None:
            chosen.append((frame["seq"], robots[decision.index]["leader"]))
    return chosen


def test_an_oncoming_robot_is_not_taken_for_the_leader_lost_in_a_right_bend_when_our_motion_is_known():
    # loop_dyn_duckiebots seed 2, recorded: in the right bend the leader left the view to the right, and a
    # robot coming the other way closed in from ahead-left; 0.8 s after the loss it was at the lost leader's
    # range, and the camera-frame rule took it for the leader: the follower stopped "too close" to it.
    data = json.loads((DATA / "association_loop_dyn_s2.json").read_text())
    frames, forward = data["frames"], data["meta"]["camera_forward_m"]
    old = _replayed(frames, forward, use_motion=False)
    assert any(not is_leader for _, is_leader in old), "the camera-frame rule took another robot (the case)"
    new = _replayed(frames, forward, use_motion=True)
    assert new and all(is_leader for _, is_leader in new), [seq for seq, is_leader in new if not is_leader]
    assert len(new) >= 0.9 * sum(1 for _, is_leader in old if is_leader)  # and the leader as often as before


def test_a_leader_cut_by_the_images_side_and_placed_farther_each_frame_does_not_walk_the_track_away():
    # loop_dyn_duckiebots seed 0, recorded with our motion known: 0.45 m ahead at +34 deg in a left bend,
    # the leader ran off the image's left side, and DOLO placed what was left of it 0.13 m farther in one
    # frame (0.58 -> 0.71 m), then farther still; with a 0.12 m range gate the track followed, step by step,
    # out to another robot 1 m ahead, the follower sped up to close that gap and drove into the leader.
    data = json.loads((DATA / "association_loop_dyn_s0_walk.json").read_text())
    frames, forward = data["frames"], data["meta"]["camera_forward_m"]
    loose = _replayed(frames, forward, use_motion=True,
                      params=AssociationParams(range_gate_m=0.12, range_rate_ego_mps=0.35))
    assert any(not is_leader for _, is_leader in loose), "the loose gate walked to another robot (the case)"
    chosen = _replayed(frames, forward, use_motion=True)
    assert sum(not is_leader for _, is_leader in chosen) <= 1, [seq for seq, is_leader in chosen if not is_leader]
    assert sum(is_leader for _, is_leader in chosen) >= 0.9 * sum(is_leader for _, is_leader in loose)


def _at_the_wide_gate_and_the_default(fixture: str, wide_params: AssociationParams = AssociationParams(
        gate_speed_ego_mps=0.4, range_rate_ego_mps=0.35)) -> tuple[list, list]:
    """Replayed with our motion at a gate's old growth (``wide_params``: 0.4 m/s), where something other than
    the leader is taken (the case), and at the default, where only the leader is; both choices returned."""
    data = json.loads((DATA / fixture).read_text())
    frames, forward = data["frames"], data["meta"]["camera_forward_m"]
    wide = _replayed(frames, forward, use_motion=True, params=wide_params)
    assert any(not is_leader for _, is_leader in wide), f"at {wide_params} another robot is taken (the case)"
    chosen = _replayed(frames, forward, use_motion=True)
    assert chosen and all(is_leader for _, is_leader in chosen), [seq for seq, is_leader in chosen if not is_leader]
    return wide, chosen


def test_a_false_robot_on_the_images_other_side_does_not_take_the_leader_lost_to_the_right():
    # fused6 regress_4way_adam seed 1, recorded: close behind the leader turning right, the leader left the
    # view at -44 deg; 1.0 s later DOLO saw a "duckiebot" at +31 deg, 0.4 m away (nothing was there), 0.5 m
    # from the lost leader's prediction. A gate grown at 0.4 m/s took it for the leader found again, and the
    # follower steered left at it, off the road, into a house and a cone.
    wide, chosen = _at_the_wide_gate_and_the_default("association_regress_s1_other_side.json")
    assert len(chosen) >= sum(is_leader for _, is_leader in wide)  # the leader kept as long as before


def test_a_leader_cut_by_the_images_side_is_not_traded_for_a_robot_behind_it():
    # loop_dyn_duckiebots seed 1, recorded: the leader came back into view cut by the image's right side,
    # placed by DOLO at 0.8 m (truly 0.47); a robot 1 m ahead, just beyond it, continued that new track and
    # was confirmed as the leader; the follower sped after it and touched a cone and the leader.
    _at_the_wide_gate_and_the_default("association_loop_dyn_s1_cut.json")


def test_a_robot_on_the_left_is_not_taken_for_a_leader_lost_to_the_right_a_second_before():
    # realistic, loop_obstacles seed 13, recorded: in an S bend the leader left the view to the right (-74 deg,
    # 0.34 m); 1 s later a robot on the left (0.26 m, +52 deg), 0.45 m from the lost leader's prediction, was
    # inside a gate grown at 0.3 m/s and became the leader; the follower steered after it, off the lane.
    wide, chosen = _at_the_wide_gate_and_the_default("association_loop_obstacles_s13_left.json",
                                                     AssociationParams(gate_speed_ego_mps=0.3))
    assert sum(is_leader for _, is_leader in chosen) >= sum(is_leader for _, is_leader in wide)


def _lost_leader_then(candidate_x: float, params: AssociationParams = AssociationParams()) -> bool:
    """A leader locked 0.45 m ahead, driving away at 0.2 m/s for a second, then unseen for 0.9 s (we stand,
    our motion known): is a robot straight ahead at ``candidate_x`` taken for it, in any of a lock's frames?"""
    still = CameraMotion(0.0, 0.0, 0.0)
    assoc = LeaderAssociation(params)
    for k in range(31):
        assoc.update([robot(0.45 + 0.2 * k * DT, 0.0)], k * DT, still)
    last = 30 * DT
    for k in range(1, 27):
        assoc.update([], last + k * DT, still)
    return any(assoc.update([robot(candidate_x, 0.0)], last + (27 + k) * DT, still).index is not None
               for k in range(int(AssociationParams().confirm_hits)))


def test_a_robot_well_beyond_a_leader_lost_for_a_second_is_not_taken_for_it_with_our_motion_known():
    # realistic, loop_dyn_duckiebots seed 11: the leader lost in an S bend, 0.9 s later DOLO saw a parked robot
    # 0.4 m beyond where it was (0.79 m against 0.39 m true) and the range gate, grown at 0.35 m/s, took it; the
    # follower sped after it and ran into it. Here the leader was lost at 0.65 m and is predicted at 0.78 m (its
    # speed carried on for predict_max_s); a robot 0.37 m beyond that is inside a position gate grown at 0.3 m/s.
    case = AssociationParams(range_rate_ego_mps=0.35, gate_speed_ego_mps=0.3)
    assert _lost_leader_then(1.15, case), "at 0.35 m/s it is taken (the case)"
    assert not _lost_leader_then(1.15, AssociationParams(gate_speed_ego_mps=0.3))  # the range gate alone keeps it out
    assert not _lost_leader_then(1.15)
    assert _lost_leader_then(0.68)  # the leader, found again after braking to a stop out of view


def test_motion_known_grows_the_gate_more_slowly():
    p = AssociationParams()
    assert p.gate_speed_ego_mps < p.gate_speed_mps
    # Unseen 0.47 s with our motion known, a robot 0.5 m from the prediction is beyond the gate
    # (0.2 + 0.4 x 0.47 = 0.39 m); without, it is inside (0.2 + 0.8 x 0.47 = 0.57 m).
    for motion, kept in ((None, True), (CameraMotion(0.0, 0.0, 0.0), False)):
        assoc = LeaderAssociation()
        seen_for_a_lock(assoc, [robot(0.5, 0.0)], 0.0, motion)
        for k in range(1, 15):
            assoc.update([], k * DT, motion)
        assert (assoc.update([robot(0.5, 0.5)], 15 * DT, motion).index is not None) == kept, motion


# --- the node's FrameTracker gives the mode the motion ---------------------------------


class _Recorder:
    def __init__(self):
        self.motions = []

    def estimate(self, bgr, camera, stamp, motion=None):
        self.motions.append(motion)
        return Estimate(found=False)

    def reset(self):
        pass


def test_the_frame_tracker_turns_commands_into_the_modes_motion():
    from tests.test_tracker_node import CAMERA, camera_info, image

    clock = [100.0]
    recorder = _Recorder()
    tracker = FrameTracker("dolo", recorder, ego=EgoMotion(response=INSTANT), clock=lambda: clock[0])
    tracker.on_camera_info(camera_info())
    frame = np.zeros((CAMERA.height, CAMERA.width, 3), np.uint8)
    tracker.on_image(image(frame, 0))
    tracker.on_command(schema.Command(seq=0, stamp=0.0, linear_mps=0.3, angular_radps=0.0, source="planner"))
    tracker.on_image(image(frame, 1))
    clock[0] += 2.0  # the planner has gone quiet
    tracker.on_image(image(frame, 2))
    first, second, third = recorder.motions
    assert first is None and third is None
    assert second.x == pytest.approx(0.3 * DT) and second.theta == pytest.approx(0.0)
    without = _Recorder()
    plain = FrameTracker("aruco", without)
    plain.on_camera_info(camera_info())
    plain.on_command(schema.Command(seq=0, stamp=0.0, linear_mps=0.3, angular_radps=0.0))
    plain.on_image(image(frame, 0))
    plain.on_image(image(frame, 1))
    assert without.motions == [None, None]
