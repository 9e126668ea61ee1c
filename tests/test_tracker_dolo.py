"""The DOLO tracker mode: the rear-point conversion against the sim's own labels, leader association,
the Target and sightings it makes of real sim frames with the shipped model, and the planner's use of
the uncertainty a tracker states."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from services.planner.trackers import Noise, Policy, TrackerPolicy
from services.tracker.association import AssociationParams, Candidate, LeaderAssociation
from services.tracker.dolo import rear_point
from services.tracker.node import DEFAULTS, FrameTracker, build_parser, make_estimator
from shared import params, schema
from shared.camera import Camera

REPO = Path(__file__).resolve().parent.parent
SAMPLE = REPO / "tests/data/dolo_sample/episodes"


def sample_frames():
    """(image path, label entry) of every frame of the committed DOLO sample."""
    for labels in sorted(SAMPLE.glob("*/labels.jsonl")):
        for line in labels.read_text().splitlines():
            entry = json.loads(line)
            yield labels.parent / entry["image"], entry


def camera_of(entry: dict) -> Camera:
    cam = entry["camera"]
    return Camera(entry["width"], entry["height"], np.asarray(cam["K"], float).reshape(3, 3), np.zeros(0),
                  cam["height_m"], cam["pitch_rad"], cam["forward_m"])


# --- the rear point: what Target.distance_m means for every tracker -------------------


def test_rear_point_matches_the_sims_rear_distance_labels():
    robots = [(o, e) for _, e in sample_frames() for o in e["objects"] if o["rear_distance_m"] is not None]
    assert len(robots) >= 5
    for obj, entry in robots:
        distance, _ = rear_point(obj["distance_m"], obj["bearing_rad"], obj["yaw_rad"], entry["camera"]["height_m"])
        assert distance == pytest.approx(obj["rear_distance_m"], abs=0.003), obj


def test_rear_point_of_a_robot_straight_ahead_is_its_centre_less_half_its_length():
    d, bearing = rear_point(0.6, 0.0, 0.0, 0.07)  # camera at the marker's height: no vertical leg
    assert d == pytest.approx(0.6 - 0.1015) and bearing == pytest.approx(0.0)
    # Turned 90 degrees left, its rear points right: the rear centre is beside the centre, not nearer.
    d, bearing = rear_point(0.6, 0.0, math.pi / 2, 0.07)
    assert d == pytest.approx(math.hypot(0.6, 0.1015)) and bearing < 0


# --- association ---------------------------------------------------------------------


def robot(x: float, y: float, hist=None, score: float = 0.95) -> Candidate:
    # A box that moves with the ground point, roughly as the camera would see it.
    u, size = 320 - 400 * y / x, 60 / x
    return Candidate(np.array([x, y]), np.array([u - size, 240 - size, u + size, 240 + size]), hist, score)


CONFIRM = AssociationParams().confirm_hits


def seen_for_a_lock(assoc: LeaderAssociation, candidates: list[Candidate], t: float, motion=None):
    """The same candidates in as many frames as a lock takes (1/30 s apart, the last at ``t``, each with
    our ``motion``): the last frame's decision."""
    decisions = [assoc.update(candidates, t - (CONFIRM - 1 - k) / 30, motion) for k in range(int(CONFIRM))]
    assert all(d.index is None for d in decisions[:-1]), "a lock before it was confirmed"
    return decisions[-1]


def test_first_lock_is_the_robot_where_a_leader_is_expected():
    assoc = LeaderAssociation(AssociationParams(expect_x_m=0.45))
    decision = seen_for_a_lock(assoc, [robot(0.30, 0.25), robot(0.50, 0.0)], 0.0)
    assert (decision.index, decision.event, decision.track_id) == (1, "acquired", 1)


def test_one_frames_strong_detection_is_no_lock_and_a_robot_seen_frame_after_frame_is():
    # udem1: the leader long gone round a bend, a house wall scored 0.68 "duckiebot" in one frame, 1 m ahead;
    # taken for the leader, it steered the follower left off the road.
    assert CONFIRM >= 2
    assoc = LeaderAssociation()
    seen_for_a_lock(assoc, [robot(0.45, 0.0)], 0.0)
    assert [assoc.update([], t / 30).event for t in range(1, 40)].count("lost") == 1
    flashes = [assoc.update([robot(0.95, 0.1)] if k % 2 == 0 else [], 5.0 + k * 0.2) for k in range(10)]
    assert all(d.index is None for d in flashes), "a detection never seen twice in a row is no lock"
    assert assoc.update([robot(0.95, 0.1)], 7.0).index is None  # a first sighting: tentative
    assert assoc.update([robot(0.5, 0.0)], 7.0 + 1 / 30).index is None  # another place: not the same track
    decision = seen_for_a_lock(assoc, [robot(0.6, 0.05)], 8.0)
    assert (decision.index, decision.event) == (0, "switched")
    single = LeaderAssociation(AssociationParams(confirm_hits=1))  # the old rule: the first frame locks
    assert single.update([robot(0.95, 0.1)], 0.0).event == "acquired"


def test_the_track_keeps_to_its_robot_when_another_comes_nearer_and_crisper():
    assoc = LeaderAssociation()
    seen_for_a_lock(assoc, [robot(0.50, 0.0)], 0.0)
    for k in range(1, 30):
        t = k / 30
        leader = robot(0.50 + 0.1 * t, 0.02 * t)  # drifting slowly
        other = robot(0.80 - 0.9 * t, 0.25)  # oncoming in the other lane, ending nearer than the leader
        decision = assoc.update([other, leader], t)
        assert decision.index == 1 and decision.event == "", (k, decision)


def test_a_vanished_track_is_lost_once_a_robot_elsewhere_is_refused_and_after_the_memory_a_switch():
    p = AssociationParams(lost_after_s=0.5, memory_s=2.0)
    assoc = LeaderAssociation(p)
    seen_for_a_lock(assoc, [robot(0.5, 0.0)], 0.0)
    events = [assoc.update([], t).event for t in (0.1, 0.3, 0.6, 0.7)]
    assert events == ["", "", "lost", ""]
    parked = robot(0.9, 0.5)  # 0.64 m from where the leader was: beyond where it could have got to
    assert assoc.update([parked], 0.8).index is None
    later = seen_for_a_lock(assoc, [parked], 2.5)  # the memory has run out: take it, and say it may be another robot
    assert (later.index, later.event, later.track_id) == (0, "switched", 2)


def test_the_leader_seen_again_where_it_was_heading_is_reacquired_not_switched():
    assoc = LeaderAssociation(AssociationParams(lost_after_s=0.3))
    for k in range(10):  # moving left across the image at 0.3 m/s
        assoc.update([robot(0.5, 0.03 * k)], k / 30)
    assoc.update([], 0.3)
    assert assoc.update([], 0.7).event == "lost"
    again = seen_for_a_lock(assoc, [robot(0.5, 0.03 * 9 + 0.3 * 0.6)], 0.9)
    assert again.event == "acquired" and again.track_id == 2


def test_appearance_breaks_a_tie_between_two_robots_at_the_predicted_place():
    red, blue = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    assoc = LeaderAssociation()
    seen_for_a_lock(assoc, [robot(0.5, 0.0, red)], 0.0)
    decision = assoc.update([robot(0.5, 0.01, blue), robot(0.5, -0.01, red)], 1 / 30)
    assert decision.index == 1


def test_association_parameters_reject_an_unknown_key():
    with pytest.raises(ValueError, match="association.gate"):
        AssociationParams.from_params({"gate": 0.2})


# --- the mode on real sim frames, with the shipped model -------------------------------


def dolo_tracker() -> FrameTracker:
    args = build_parser().parse_args(["dolo"])
    return FrameTracker("dolo", make_estimator("dolo", params.load_params(DEFAULTS), args))


def test_the_mode_finds_the_leader_in_a_sim_frame_and_reports_everything_it_saw():
    def whole_robot(o):
        return o["class"] == "duckiebot" and o["visible_fraction"] == 1.0 and not o["truncated"]

    path, entry = next((p, e) for p, e in sample_frames()
                       if any(whole_robot(o) and 0.3 < o["distance_m"] < 0.8 for o in e["objects"]))
    truth = next(o for o in entry["objects"] if whole_robot(o))
    tracker = dolo_tracker()
    cam = camera_of(entry)
    tracker.on_camera_info(schema.CameraInfo(width=cam.width, height=cam.height, K=cam.K.ravel().tolist(),
                                             camera_height_m=cam.height_m, camera_pitch_rad=cam.pitch_rad,
                                             camera_forward_m=cam.forward_m))
    bgr = cv2.imread(str(path))
    for seq in range(1, int(CONFIRM) + 1):  # the same frame as often as a lock takes: the last answer
        target = tracker.on_image(schema.Image(seq=seq, stamp=seq / 30, width=bgr.shape[1], height=bgr.shape[0],
                                               data=bgr.tobytes()))
    seq = int(CONFIRM)
    assert target.found and target.tracker == "dolo" and target.seq == seq
    # Both of the rear marker's centre, as ArUco measures them.
    _, rear_bearing = rear_point(truth["distance_m"], truth["bearing_rad"], truth["yaw_rad"], cam.height_m)
    assert target.distance_m == pytest.approx(truth["rear_distance_m"], abs=0.08)
    assert target.bearing_rad == pytest.approx(rear_bearing, abs=0.1)
    assert target.box is not None and target.box.label == "duckiebot"
    # The bins are the model's own, with their probabilities.
    assert len(target.distance_bin_probs) == 5 and sum(target.distance_bin_probs) == pytest.approx(1, abs=1e-3)
    assert target.distance_bin == int(np.argmax(target.distance_bin_probs))
    assert target.distance_sigma_m > 0 and target.yaw_sigma_rad > 0
    assert (target.track_id, target.track_event) == (1, "acquired")
    sightings = tracker.sightings
    assert isinstance(sightings, schema.Sightings) and sightings.seq == seq
    assert sum(s.is_leader for s in sightings.objects) == 1
    assert {s.label for s in sightings.objects} <= {"duckiebot", "duckie"}
    # Both round-trip through the schema, as they go onto the bus.
    assert schema.decode(schema.encode(target), schema.Target) == target
    assert schema.decode(schema.encode(sightings), schema.Sightings) == sightings


def test_a_frame_with_nothing_in_it_is_an_answer_with_no_sightings():
    tracker = dolo_tracker()
    tracker.on_camera_info(schema.CameraInfo(width=640, height=480, K=[320, 0, 319.5, 0, 320, 239.5, 0, 0, 1],
                                             camera_height_m=0.108, camera_pitch_rad=0.33))
    grey = np.full((480, 640, 3), 90, np.uint8)
    target = tracker.on_image(schema.Image(seq=1, stamp=0.0, width=640, height=480, data=grey.tobytes()))
    assert not target.found and tracker.sightings.objects == []


def test_a_missing_model_is_a_clear_error():
    args = build_parser().parse_args(["dolo", "--model", "no/such/model.onnx"])
    with pytest.raises(Exception, match="no/such/model.onnx"):
        make_estimator("dolo", params.load_params(DEFAULTS), args)


# --- the planner's side: the stated uncertainty ----------------------------------------


def test_fuse_weighs_by_the_stated_sigma_and_prefer_by_the_configured_noise():
    target = schema.Target(tracker="dolo", found=True, distance_m=0.5, confidence=0.25, distance_sigma_m=0.07,
                           bearing_sigma_rad=0.04, yaw_sigma_rad=0.3)
    noise = {"dolo": Noise(0.05, 0.03, 0.25)}
    fused = TrackerPolicy(Policy.parse("fuse"), noise=noise).measurement_sigmas("dolo", target)
    assert (fused.distance_m, fused.bearing_rad, fused.yaw_rad) == (0.07, 0.04, 0.3)
    preferred = TrackerPolicy(Policy.parse("prefer=aruco,dolo"), noise=noise).measurement_sigmas("dolo", target)
    assert preferred.distance_m == pytest.approx(0.05 / math.sqrt(0.25))
    unstated = schema.Target(tracker="x", found=True, distance_m=0.5, confidence=1.0)
    assert TrackerPolicy(Policy.parse("fuse"), noise=noise).measurement_sigmas("dolo", unstated).distance_m == 0.05


def test_fuse_lands_nearer_the_tracker_that_states_the_smaller_sigma():
    policy = TrackerPolicy(Policy.parse("fuse"))
    for name in ("aruco", "dolo"):
        policy.set_alive(name, True)
    policy.observe("aruco", schema.Target(tracker="aruco", found=True, stamp=1.0, distance_m=0.50, confidence=1.0,
                                          distance_sigma_m=0.005, bearing_sigma_rad=0.01, yaw_sigma_rad=0.05))
    policy.observe("dolo", schema.Target(tracker="dolo", found=True, stamp=1.0, distance_m=0.60, confidence=1.0,
                                         distance_sigma_m=0.05, bearing_sigma_rad=0.03, yaw_sigma_rad=0.2))
    leader = policy.update(1.0)
    assert leader is not None and set(leader.trackers) == {"aruco", "dolo"}
    assert 0.50 < leader.distance_m < 0.505  # inverse-variance: 100 to 1 for ArUco


def test_a_leader_cut_by_the_images_side_is_tracked_but_not_measured():
    path = SAMPLE / "udem1-0000/images/000003.jpg"  # the leader close, its box running off the right side
    entry = next(e for p, e in sample_frames() if p == path)
    bgr = cv2.imread(str(path))
    args = build_parser().parse_args(["dolo"])
    group = params.load_params(DEFAULTS)
    group["dolo"]["edge_margin_px"] = 2
    cutter = make_estimator("dolo", group, args)
    cut = [cutter.estimate(bgr, camera_of(entry), k / 30) for k in range(int(CONFIRM))][-1]
    assert not cut.found and cut.track_event == "acquired"
    assert any(s.is_leader and s.box.x1 >= 638 for s in cut.sightings), "still the leader in the sightings"
    group["dolo"]["edge_margin_px"] = -1
    measurer = make_estimator("dolo", group, args)
    measured = [measurer.estimate(bgr, camera_of(entry), k / 30) for k in range(int(CONFIRM))][-1]
    assert measured.found


def test_a_robot_at_another_range_is_not_the_leader_even_where_the_prediction_points():
    assoc = LeaderAssociation()
    for k in range(10):  # we turn: the leader, 0.55 m away, sweeps right across the image
        assoc.update([robot(0.55 * math.cos(-0.05 * k), 0.55 * math.sin(-0.05 * k))], k / 30)
    # It leaves the view; a parked robot 1.2 m away appears right where the sweep would have taken it.
    parked = robot(1.2 * math.cos(-0.9), 1.2 * math.sin(-0.9))
    decisions = [assoc.update([parked], 9 / 30 + k / 30) for k in range(1, 45)]
    assert all(d.index is None for d in decisions)
    # The leader back at its range is taken again.
    back = seen_for_a_lock(assoc, [parked, robot(0.5 * math.cos(-0.7), 0.5 * math.sin(-0.7))], 2.0)
    assert back.index == 1


def test_a_weak_detection_continues_a_track_but_neither_refinds_it_nor_locks():
    # regress_4way_adam: the leader leaves the view to the left in a left turn; a traffic sign ahead that
    # the detector scores 0.45 "duckiebot", at the leader's range, must not take the track over.
    assoc = LeaderAssociation()
    for k in range(10):
        assoc.update([robot(0.5, 0.2 + 0.01 * k)], k / 30)
    assert assoc.update([robot(0.5, 0.3, score=0.5)], 10 / 30).index == 0  # cut by the side: still it
    sign = robot(0.42, -0.05, score=0.45)
    later = [assoc.update([sign], 10 / 30 + k / 30) for k in range(4, 60)]  # unseen 0.13 s, then 2 s
    assert all(d.index is None for d in later) and [d.event for d in later].count("lost") == 1
    assert LeaderAssociation().update([sign], 0.0).index is None  # no first lock on it either
    # The leader, seen clearly again at its range beside the sign, is found again.
    back = seen_for_a_lock(assoc, [sign, robot(0.55, 0.35)], 10 / 30 + 1.5)
    assert back.index == 1 and back.event == "acquired"
