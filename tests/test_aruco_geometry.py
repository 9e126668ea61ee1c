"""Marker pose geometry: frames, signs, both IPPE solutions and the choice between them.

Exact projections and synthetic images (a marker warped by a known pose); the
accuracy acceptance on real sim frames is in test_aruco_sim_frames.py.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from services.tracker import pose
from services.tracker.aruco import ArucoEstimator
from tests.synthetic_marker import marker_pose_camera, render_marker, sim_like_camera

CAMERA = sim_like_camera()
SIZE = 0.05


def project(distance, bearing, yaw, drop=0.03):
    R, t = marker_pose_camera(distance, bearing, yaw, drop, CAMERA.pitch_rad)
    pts, _ = cv2.projectPoints(pose.marker_object_points(SIZE), cv2.Rodrigues(R)[0], t, CAMERA.K, None)
    return pts.reshape(4, 2)


@pytest.mark.parametrize("distance, bearing, yaw", [(0.3, 0.0, 0.0), (0.5, 0.3, -0.4), (0.9, -0.25, 0.7)])
def test_follower_frame_from_an_exact_pose(distance, bearing, yaw):
    R, t = marker_pose_camera(distance, bearing, yaw, 0.04, CAMERA.pitch_rad)
    got = pose.to_follower_frame(R, t, CAMERA.pitch_rad)
    assert got == pytest.approx((distance, bearing, yaw), abs=1e-9)


def test_signs_a_leader_left_of_us_turned_left():
    # Image x grows to the right, so a marker left of centre is at positive bearing.
    corners = project(0.5, 0.3, 0.5)
    assert corners[:, 0].mean() < CAMERA.K[0, 2]
    # Turned left, its rear face's right edge (corners 1, 2) swings away from us,
    # so it looks shorter than the left edge.
    left_edge = corners[3, 1] - corners[0, 1]
    right_edge = corners[2, 1] - corners[1, 1]
    assert right_edge < left_edge
    cands = pose.solve_candidates(corners, SIZE, CAMERA.K, None, CAMERA.pitch_rad)
    assert cands[0].bearing_rad == pytest.approx(0.3, abs=1e-6)
    assert cands[0].yaw_rad == pytest.approx(0.5, abs=1e-6)


def test_ippe_keeps_both_solutions_and_they_mirror_yaw_about_the_line_of_sight():
    cands = pose.solve_candidates(project(0.6, 0.1, 0.35), SIZE, CAMERA.K, None, CAMERA.pitch_rad)
    assert len(cands) == 2
    assert cands[0].yaw_rad == pytest.approx(0.35, abs=1e-6)
    # The mirror image faces the camera as far the other way: about 2*bearing - yaw.
    assert cands[1].yaw_rad == pytest.approx(2 * 0.1 - 0.35, abs=0.05)
    assert cands[1].distance_m == pytest.approx(0.6, rel=0.01)


def _candidate(yaw, error):
    return pose.Candidate(np.eye(3), np.array([0, 0, 1.0]), error, 1.0, 0.0, yaw)


def test_a_clearly_better_fit_wins_whatever_came_before():
    chosen, ambiguous = pose.choose([_candidate(0.4, 0.05), _candidate(-0.4, 0.6)], previous_yaw=-0.4)
    assert chosen.yaw_rad == 0.4 and not ambiguous


def test_near_equal_fits_follow_the_previous_yaw():
    pair = [_candidate(0.4, 0.10), _candidate(-0.3, 0.12)]
    assert pose.choose(pair, previous_yaw=-0.35)[0].yaw_rad == -0.3
    assert pose.choose(pair, previous_yaw=0.3)[0].yaw_rad == 0.4
    chosen, ambiguous = pose.choose(pair, previous_yaw=None)
    assert ambiguous and chosen.yaw_rad == -0.3  # no history: the smaller |yaw| (a leader ahead, same way)


def test_continuity_carries_a_square_on_marker_through_noise():
    """A marker nearly square-on, corners jittered by 0.3 px: the best-fit solution
    alone flips its yaw's sign from frame to frame; with continuity it does not."""
    rng = np.random.default_rng(4)
    truth_yaw = 0.12
    exact = project(0.7, 0.0, truth_yaw)
    previous, flips_best, flips_chosen = None, 0, 0
    for _ in range(60):
        noisy = exact + rng.normal(0, 0.3, exact.shape)
        cands = pose.solve_candidates(noisy, SIZE, CAMERA.K, None, CAMERA.pitch_rad)
        chosen, _ = pose.choose(cands, previous)
        previous = chosen.yaw_rad
        flips_best += cands[0].yaw_rad * truth_yaw < 0
        flips_chosen += chosen.yaw_rad * truth_yaw < 0
    assert flips_best >= 5
    assert flips_chosen == 0


def test_a_fronto_parallel_marker_still_gets_a_pose():
    # IPPE degenerates on an exact square; the SQPNP fallback answers.
    R, t = marker_pose_camera(0.3, 0.0, 0.0, 0.0, 0.0)
    pts, _ = cv2.projectPoints(pose.marker_object_points(SIZE), cv2.Rodrigues(R)[0], t, CAMERA.K, None)
    cands = pose.solve_candidates(pts.reshape(4, 2), SIZE, CAMERA.K, None, 0.0)
    assert cands and cands[0].distance_m == pytest.approx(0.3, abs=1e-6)
    assert cands[0].yaw_rad == pytest.approx(0.0, abs=1e-6)


# The far pose is seen clearly obliquely: at 0.8 m a marker seen nearly square-on has
# two IPPE yaws that pixel noise alone picks between (see pose.choose), and which one a
# single frame gets then depends on where the marker falls in the pixel grid.
@pytest.mark.parametrize("distance, bearing, yaw", [(0.25, 0.0, 0.05), (0.45, 0.25, 0.6), (0.35, -0.1, -0.6),
                                                    (0.8, -0.2, 0.3)])
def test_estimator_on_a_rendered_marker(distance, bearing, yaw):
    image = render_marker(CAMERA, distance, bearing, yaw, marker_id=0, drop_m=0.03)
    est = ArucoEstimator(marker_id=0, marker_size_m=SIZE).estimate(image, CAMERA, 0.0)
    assert est.found
    assert est.distance_m == pytest.approx(distance, rel=0.03)
    assert est.bearing_rad == pytest.approx(bearing, abs=math.radians(1))
    assert est.yaw_rad == pytest.approx(yaw, abs=math.radians(8))
    assert est.reprojection_error_px < 1.0 and 0 < est.confidence <= 1


def test_another_id_is_not_our_leader():
    image = render_marker(CAMERA, 0.4, 0.0, 0.1, marker_id=7, drop_m=0.03)
    assert not ArucoEstimator(marker_id=0, marker_size_m=SIZE).estimate(image, CAMERA, 0.0).found
    assert ArucoEstimator(marker_id=7, marker_size_m=SIZE).estimate(image, CAMERA, 0.0).found


def test_the_upright_refit_recovers_an_exact_pose():
    exact = project(0.8, 0.1, -0.3)
    cands = pose.solve_candidates(exact, SIZE, CAMERA.K, None, CAMERA.pitch_rad)
    fitted = pose.refine_upright(cands[0], exact, SIZE, CAMERA.K, CAMERA.pitch_rad)
    assert (fitted.distance_m, fitted.bearing_rad, fitted.yaw_rad) == pytest.approx((0.8, 0.1, -0.3), abs=1e-6)
    assert fitted.reprojection_error_px < 1e-6
