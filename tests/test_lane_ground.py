"""Ground projection geometry (synthetic points: the camera model alone)."""

import math

import numpy as np

from services.lane.ground import Camera


def camera(D=()):
    f = 240 / math.tan(math.radians(37.5))
    K = np.array([[f, 0, 319.5], [0, f, 239.5], [0, 0, 1.0]])
    return Camera(640, 480, K, np.asarray(D, float), 0.108, math.radians(19.15), 0.066)


def test_image_centre_ray_meets_ground_at_height_over_tan_pitch():
    cam = camera()
    g, ok = cam.to_ground(np.array([[319.5, 239.5]]))
    assert ok[0]
    assert abs(g[0, 0] - (0.066 + 0.108 / math.tan(math.radians(19.15)))) < 1e-9 and abs(g[0, 1]) < 1e-12


def test_ground_to_image_and_back_round_trips():
    cam = camera()
    pts = np.array([[0.2, 0.1], [0.5, -0.15], [0.9, 0.0], [0.15, -0.05]])
    back, ok = cam.to_ground(cam.to_image(pts))
    assert ok.all() and np.allclose(back, pts, atol=1e-9)


def test_left_of_image_is_left_of_robot_and_sky_is_rejected():
    cam = camera()
    g, ok = cam.to_ground(np.array([[100.0, 400.0], [540.0, 400.0], [320.0, 50.0]]))
    assert ok[:2].all() and not ok[2]
    assert g[0, 1] > 0 > g[1, 1]


def test_scaled_camera_sees_the_same_ground():
    cam = camera()
    half = cam.scaled(0.5, 0.5)
    px = np.array([[200.0, 300.0]])
    a, _ = cam.to_ground(px)
    b, _ = half.to_ground((px + 0.5) * 0.5 - 0.5)
    assert np.allclose(a, b, atol=1e-9)
    assert abs(half.row_at_distance(0.5) - ((cam.row_at_distance(0.5) + 0.5) * 0.5 - 0.5)) < 1e-9
