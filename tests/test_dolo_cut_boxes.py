"""benchmarks/dolo_cut_boxes.py: DOLO's leader errors split by boxes cut by the image's side."""

from __future__ import annotations

import math

import pytest

from benchmarks import dolo_cut_boxes
from shared import schema
from tools.eval.episode import Episode

FORWARD = 0.066


def _episode(detections: list[tuple[schema.Box, float, float, float]]) -> Episode:
    """One frame per detection: the follower at the origin heading +x, the leader 0.5 m ahead of its camera, 0.1 m
    left, turned 0.3 rad; each detection (box, x_m, y_m, yaw_rad) DOLO's reading of it."""
    episode = Episode()
    episode.infos.append(schema.CameraInfo(width=640, height=480, K=[320, 0, 320, 0, 320, 240, 0, 0, 1],
                                           camera_height_m=0.1, camera_pitch_rad=0.26, camera_forward_m=FORWARD))
    for seq, (box, x, y, yaw) in enumerate(detections):
        truth_box = schema.Box(x0=box.x0, y0=box.y0, x1=box.x1, y1=box.y1, label="duckiebot")
        episode.truths.append(schema.GroundTruth(
            seq=seq, follower=schema.Pose2D(x=0.0, y=0.0, theta=0.0),
            leader=schema.Pose2D(x=FORWARD + 0.5, y=0.1, theta=0.3), leader_distance_m=0.45, leader_bearing_rad=0.2,
            leader_yaw_rad=0.3, leader_visible=True, leader_box=truth_box))
        episode.sightings["dolo"][seq] = schema.Sightings(seq=seq, tracker="dolo", objects=[schema.Sighting(
            label="duckiebot", score=0.9, box=box, distance_m=math.hypot(x, y), bearing_rad=math.atan2(y, x), x_m=x,
            y_m=y, yaw_rad=yaw, is_leader=True)])
    return episode


def test_errors_are_against_the_truths_leader_centre_and_split_by_the_images_side():
    whole = schema.Box(x0=200, y0=100, x1=400, y1=250, label="duckiebot")
    cut = schema.Box(x0=560, y0=100, x1=640, y1=250, label="duckiebot")
    rows = dolo_cut_boxes.leader_errors(_episode([(whole, 0.52, 0.1, 0.3), (cut, 0.5, -0.05, 0.3 + math.radians(40))]))
    assert [r.cut for r in rows] == [False, True]
    assert rows[0].position_m == pytest.approx(0.02, abs=1e-9) and rows[0].yaw_deg == pytest.approx(0.0, abs=1e-9)
    assert rows[1].position_m == pytest.approx(0.15, abs=1e-9) and rows[1].yaw_deg == pytest.approx(40.0)
    figures = dolo_cut_boxes.summary(rows)
    assert figures["whole"]["n"] == 1 and figures["cut"]["position_p50_m"] == pytest.approx(0.15)


def test_a_detection_of_something_else_is_not_counted_and_an_empty_split_is_none():
    elsewhere = schema.Box(x0=0, y0=0, x1=50, y1=50, label="duckiebot")
    episode = _episode([(schema.Box(x0=200, y0=100, x1=400, y1=250, label="duckiebot"), 0.5, 0.1, 0.3)])
    episode.sightings["dolo"][0].objects[0].box = elsewhere  # no overlap with the true leader box: another robot
    assert dolo_cut_boxes.leader_errors(episode) == []
    assert dolo_cut_boxes.summary([]) == {"whole": None, "cut": None}
