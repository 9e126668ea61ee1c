"""Lane detector on real gym-duckietown frames with their ground truth (tests/data/lane)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from services.lane import overlay
from services.lane.detector import DEFAULTS, LaneDetector
from shared.camera import Camera
from shared.params import load_params

DATA = Path(__file__).parent / "data/lane"
FRAMES = [json.loads(line) for line in (DATA / "frames.jsonl").read_text().splitlines() if line.strip()]


# Known misses, kept so a fix shows up (strict xfail): a duckie beside a yellow line
# that bends at the next tile, no white line in view, reads as facing the wrong way.
KNOWN = {"lane_loop_dyn_duckiebots_0005.jpg": "duckie + bending yellow, no white: reads as wrong_way"}


def frames(role, mark_known=False):
    return [pytest.param(r, id=r["file"], marks=[pytest.mark.xfail(reason=KNOWN[r["file"]], strict=True)]
                         if mark_known and r["file"] in KNOWN else []) for r in FRAMES if r["role"] == role]


@pytest.fixture(scope="module")
def detector():
    return LaneDetector(load_params(DEFAULTS))


def run(detector, row):
    cam = Camera.from_info(SimpleNamespace(**row["camera"]))
    return detector.detect(cv2.imread(str(DATA / row["file"])), cam), cam


@pytest.mark.parametrize("row", frames("lane", True) + frames("stop", True))
def test_lane_pose_matches_truth(detector, row):
    det, _ = run(detector, row)
    assert det.pose.valid, f"no estimate: {det.pose.status}"
    assert abs(det.pose.lateral_m - row["lane_offset_m"]) < 0.02
    # Per frame the heading may miss by a few degrees where a cross street's lines are
    # in view; the median test below holds the goal.
    assert abs(math.degrees(det.pose.heading_rad - row["lane_heading_rad"])) < 6.5


def test_lane_pose_median_error_over_fixtures(detector):
    errors = [(abs(d.pose.lateral_m - r["lane_offset_m"]), abs(d.pose.heading_rad - r["lane_heading_rad"]))
              for r in FRAMES if r["role"] in ("lane", "stop") and r["file"] not in KNOWN
              for d in [run(detector, r)[0]] if d.pose.valid]
    lat, head = np.median(np.array(errors), axis=0)
    assert lat < 0.01 and math.degrees(head) < 2.0


@pytest.mark.parametrize("row", frames("stop"))
def test_stop_line_distance_matches_truth(detector, row):
    det, _ = run(detector, row)
    assert det.stop_line is not None
    assert abs(det.stop_line.distance_m - row["stop_line_distance_m"]) < 0.05
    assert det.stop_line.length_px > 100


@pytest.mark.parametrize("row", frames("lane"))
def test_no_stop_line_on_an_open_road(detector, row):
    assert run(detector, row)[0].stop_line is None


@pytest.mark.parametrize("row", frames("red_object"))
def test_a_red_object_on_the_road_is_not_a_stop_line(detector, row):
    # a parked red duckiebot's lower edge is a near-horizontal red edge across the lane; only the
    # depth test (paint is a thin strip of even depth) tells it from a stop line
    det, _ = run(detector, row)
    assert len(det.red_segments) > 0  # the red edges are there
    assert det.stop_line is None


def test_the_depth_test_tells_a_painted_strip_from_a_standing_object(detector):
    row = next(r for r in FRAMES if r["role"] == "stop")
    cam = Camera.from_info(SimpleNamespace(**row["camera"])).scaled(0.5, 0.5)
    distance = 0.25
    edge = int(round(cam.row_at_distance(distance)))
    depth = int(round(edge - cam.row_at_distance(distance + detector.p["red"]["strip_m"])))
    line = np.array([[60.0, edge], [260.0, edge]])
    strip = np.zeros((cam.height, cam.width), np.uint8)
    strip[edge - depth + 1:edge + 1, 40:280] = 255
    assert detector._flat_strip(strip, line, distance, cam)
    tall = np.zeros_like(strip)
    tall[edge - 6 * depth:edge + 1, 40:280] = 255  # red far above the edge: a body, not paint
    assert not detector._flat_strip(tall, line, distance, cam)
    ragged = strip.copy()
    for k, col in enumerate(range(40, 280, 20)):
        ragged[edge - (k % 3 + 1) * depth:edge + 1, col:col + 20] = 255  # depth jumping from column to column
    assert not detector._flat_strip(ragged, line, distance, cam)
    holes = strip.copy()
    holes[:, 60:200] = 0  # most columns have no red at the edge
    assert not detector._flat_strip(holes, line, distance, cam)


@pytest.mark.parametrize("row", frames("off_road"))
def test_no_road_gives_no_estimate(detector, row):
    det, _ = run(detector, row)
    assert not det.pose.valid and det.pose.status in ("off_road", "no_lines")


@pytest.mark.parametrize("row", frames("wrong_way"))
def test_facing_against_the_lane_says_wrong_way(detector, row):
    det, _ = run(detector, row)
    assert not det.pose.valid and det.pose.status == "wrong_way"


def test_blank_road_has_no_lines(detector):
    row = FRAMES[0]
    cam = Camera.from_info(SimpleNamespace(**row["camera"]))
    grey = np.full((480, 640, 3), 55, np.uint8)  # bare asphalt colour: road, but no markings
    det = detector.detect(grey, cam)
    assert not det.pose.valid and det.pose.status == "no_lines" and det.stop_line is None


def test_half_resolution_frame_gives_the_same_pose(detector):
    row = next(r for r in FRAMES if r["role"] == "lane")
    full, cam = run(detector, row)
    small = cv2.resize(cv2.imread(str(DATA / row["file"])), (320, 240), interpolation=cv2.INTER_AREA)
    half = detector.detect(small, cam)  # the camera model is rescaled to the frame it is given
    assert half.pose.valid
    assert abs(half.pose.lateral_m - full.pose.lateral_m) < 0.01
    assert abs(half.pose.heading_rad - full.pose.heading_rad) < math.radians(2)


def test_overlay_draws_on_a_copy(detector):
    row = next(r for r in FRAMES if r["role"] == "stop")
    det, cam = run(detector, row)
    frame = cv2.imread(str(DATA / row["file"]))
    img = overlay.draw(frame, det, cam, detector.p)
    assert img.shape == frame.shape and not np.array_equal(img, frame)
    assert np.array_equal(frame, cv2.imread(str(DATA / row["file"])))


def test_the_overlay_draws_a_bend_where_the_fit_says_it_begins():
    from services.lane.pose import LanePose

    params = {"image": {"max_distance_m": 0.9}}
    k = 1 / 0.428
    arc = overlay._lane_curve(LanePose(True, "ok", curvature=k, curvature_ahead=k), 0.117, params)
    # A marking 0.117 m left of the centre of a left bend lies on the concentric arc of radius 1/k - 0.117.
    assert np.allclose(np.hypot(arc[:, 0], arc[:, 1] - 1 / k), 1 / k - 0.117, atol=2e-3)
    entry = overlay._lane_curve(LanePose(True, "ok", curvature=0.0, curvature_ahead=-1 / 0.183,
                                         change_ahead_m=0.2), 0.0, params)
    before, after = entry[entry[:, 0] < 0.19], entry[entry[:, 0] > 0.25]
    assert np.allclose(before[:, 1], 0.0)  # straight up to the change ...
    assert len(after) and (after[:, 1] < -0.01).all()  # ... then the right bend
