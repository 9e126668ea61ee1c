"""The ArUco tracker on real sim frames against the sim's ground truth.

The frames in tests/data/aruco/ were rendered by gym-duckietown with the
leader's 3D marker (services/sim), saved as JPEG q95 by
benchmarks/aruco_fixtures.py together with the CameraInfo and GroundTruth the
sim published for them. Each frame is estimated on its own (no history), the
hardest case for the yaw: the benchmark measures the tracker over whole runs.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import msgspec
import numpy as np
import pytest

from services.tracker.aruco import ArucoEstimator
from services.tracker.node import DEFAULTS, FrameTracker
from shared import params, schema
from shared.camera import Camera
from tests.synthetic_marker import marker_texture

DATA = Path(__file__).parent / "data" / "aruco"
INDEX = {f["name"]: f for f in json.loads((DATA / "frames.json").read_text())}

# Per frame: distance (m), bearing (deg), yaw (deg). Yaw from a 5 cm marker is
# the weak part: ~15 px across at 0.9 m, and the sim draws the marker's texture
# edges without anti-aliasing, so beyond half a metre one frame's yaw is only
# good to about 10 degrees (the benchmark's medians over runs are tighter).
TOLERANCES = {
    "near_straight": (0.01, 0.5, 5.0),
    "near_turning": (0.01, 0.5, 5.0),
    "mid_straight": (0.02, 0.5, 10.0),
    "mid_turning": (0.02, 0.5, 10.0),
    "far_straight": (0.03, 0.5, 10.0),
}


def load(name: str):
    entry = INDEX[name]
    image = cv2.imread(str(DATA / entry["file"]), cv2.IMREAD_COLOR)
    assert image is not None, f"missing fixture {entry['file']}"
    info = msgspec.convert(entry["info"], schema.CameraInfo)
    truth = msgspec.convert(entry["truth"], schema.GroundTruth)
    return image, info, truth


def estimator(**overrides) -> ArucoEstimator:
    p = params.load_params(DEFAULTS)["aruco"]
    p.update(overrides)
    return ArucoEstimator.from_params(p)


def wrapped_deg(a: float, b: float) -> float:
    return abs(math.degrees(math.atan2(math.sin(a - b), math.cos(a - b))))


def paint_marker(image: np.ndarray, corners: np.ndarray, marker_id: int) -> np.ndarray:
    """Draw another DICT_4X4_50 marker (with its white margin) over the quad whose
    black square has ``corners``, the way a print on the robot would look."""
    texture = marker_texture(marker_id, cells_px=24)
    cell = texture.shape[0] / 8
    inner = np.array([[cell, cell], [7 * cell, cell], [7 * cell, 7 * cell], [cell, 7 * cell]], np.float32) - 0.5
    H = cv2.getPerspectiveTransform(inner, np.asarray(corners, np.float32))
    h, w = image.shape[:2]
    warped = cv2.warpPerspective(cv2.cvtColor(texture, cv2.COLOR_GRAY2BGR), H, (w, h), flags=cv2.INTER_AREA)
    mask = cv2.warpPerspective(np.full(texture.shape, 255, np.uint8), H, (w, h)) > 127
    out = image.copy()
    out[mask] = warped[mask]
    return out


@pytest.mark.parametrize("name", sorted(TOLERANCES))
def test_distance_bearing_and_yaw_match_the_sims_truth(name):
    image, info, truth = load(name)
    assert truth.marker_visible
    est = estimator().estimate(image, Camera.from_info(info), truth.stamp)
    d_tol, b_tol, y_tol = TOLERANCES[name]
    assert est.found, name
    assert est.distance_m == pytest.approx(truth.leader_distance_m, abs=d_tol)
    assert wrapped_deg(est.bearing_rad, truth.leader_bearing_rad) < b_tol
    assert wrapped_deg(est.yaw_rad, truth.leader_yaw_rad) < y_tol
    # The corners are where the sim projected the marker's corners.
    assert np.abs(np.asarray(est.corners) - np.asarray(truth.marker_corners)).max() < 1.5


def test_the_turning_frames_turn_the_right_way():
    # Sign conventions end to end: bearing and yaw positive to the LEFT.
    for name in ("near_turning", "mid_turning"):
        image, info, truth = load(name)
        est = estimator().estimate(image, Camera.from_info(info), truth.stamp)
        assert abs(truth.leader_yaw_rad) > math.radians(20)
        assert np.sign(est.yaw_rad) == np.sign(truth.leader_yaw_rad), name
        assert np.sign(est.bearing_rad) == np.sign(truth.leader_bearing_rad), name


def test_no_marker_in_view_is_not_found():
    image, info, truth = load("no_marker")
    assert not truth.marker_visible
    assert not estimator().estimate(image, Camera.from_info(info), truth.stamp).found


def test_a_marker_with_another_id_is_ignored():
    image, info, truth = load("near_straight")
    camera = Camera.from_info(info)
    swapped = paint_marker(image, np.asarray(truth.marker_corners), marker_id=7)
    assert not estimator().estimate(swapped, camera, truth.stamp).found
    # The painted marker is a real one: a tracker told to follow id 7 finds it where ours was.
    other = estimator(marker_id=7).estimate(swapped, camera, truth.stamp)
    assert other.found and other.distance_m == pytest.approx(truth.leader_distance_m, abs=0.01)


def test_a_second_marker_with_another_id_does_not_move_the_estimate():
    image, info, truth = load("near_straight")
    camera = Camera.from_info(info)
    decoy_corners = np.asarray(truth.marker_corners) + np.array([-160.0, 40.0])
    decoyed = paint_marker(image, decoy_corners, marker_id=11)
    alone = estimator().estimate(image, camera, truth.stamp)
    with_decoy = estimator().estimate(decoyed, camera, truth.stamp)
    assert with_decoy.found
    assert with_decoy.distance_m == pytest.approx(alone.distance_m, abs=1e-6)
    assert with_decoy.bearing_rad == pytest.approx(alone.bearing_rad, abs=1e-6)


def test_frame_tracker_turns_a_jpeg_frame_into_a_target_with_bins():
    image, info, truth = load("near_turning")
    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])
    msg = schema.Image(seq=41, stamp=truth.stamp, width=image.shape[1], height=image.shape[0],
                       encoding="jpeg", data=jpeg.tobytes())
    tracker = FrameTracker("aruco", estimator())
    assert not tracker.on_image(msg).found  # no CameraInfo yet: nothing to measure with
    tracker.on_camera_info(info)
    target = tracker.on_image(msg)
    assert target.found and target.seq == 41 and target.tracker == "aruco"
    assert target.distance_bin == 1  # 0.41 m: "close"
    assert target.rotation_bin == 0  # about 35 degrees: turned left, "very left"
    assert target.box is not None and target.box.x0 < truth.marker_corners[0][0] < target.box.x1
    assert 0 < target.confidence <= 1 and target.processing_ms > 0
