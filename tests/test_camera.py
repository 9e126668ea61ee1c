"""shared.camera, the one camera model: ground projection geometry, resizing, and
the agreement of the services that use it (lane, tracker, sim)."""

import math

import numpy as np
import pytest

from services.lane.detector import DEFAULTS as LANE_DEFAULTS
from services.lane.node import FrameLane
from services.sim.camera import CameraModel as SimCamera
from services.tracker.node import FrameTracker
from shared import schema
from shared.camera import Camera, intrinsics
from shared.params import load_params

PITCH = math.radians(19.15)


def camera(D=()):
    f = 240 / math.tan(math.radians(37.5))
    K = np.array([[f, 0, 319.5], [0, f, 239.5], [0, 0, 1.0]])
    return Camera(640, 480, K, np.asarray(D, float), 0.108, PITCH, 0.066)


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


def test_round_trip_through_a_distorted_lens():
    cam = camera(D=(-0.2, 0.05, 0.001, -0.001, 0.0))
    pts = np.array([[0.2, 0.1], [0.5, -0.15], [0.9, 0.0]])
    back, ok = cam.to_ground(cam.to_image(pts))
    assert cam.distorted and ok.all() and np.allclose(back, pts, atol=1e-4)


def test_left_of_image_is_left_of_robot_and_sky_is_rejected():
    cam = camera()
    g, ok = cam.to_ground(np.array([[100.0, 400.0], [540.0, 400.0], [320.0, 50.0]]))
    assert ok[:2].all() and not ok[2]
    assert g[0, 1] > 0 > g[1, 1]


def test_bearing_of_a_pixel_is_the_direction_of_its_ground_point():
    cam = camera()
    px = np.array([[100.0, 400.0], [319.5, 300.0], [600.0, 350.0]])
    g, _ = cam.to_ground(px)
    expected = np.arctan2(g[:, 1], g[:, 0] - cam.forward_m)
    assert np.allclose(cam.bearing(px), expected, atol=1e-12)
    assert cam.bearing(px)[0] > 0 > cam.bearing(px)[2]  # + left


def test_scaled_camera_sees_the_same_ground():
    cam = camera()
    half = cam.scaled(0.5, 0.5)
    px = np.array([[200.0, 300.0]])
    a, _ = cam.to_ground(px)
    b, _ = half.to_ground((px + 0.5) * 0.5 - 0.5)
    assert np.allclose(a, b, atol=1e-9)
    assert abs(half.row_at_distance(0.5) - ((cam.row_at_distance(0.5) + 0.5) * 0.5 - 0.5)) < 1e-9
    assert half.scaled_to(640, 480).K == pytest.approx(cam.K) and cam.scaled_to(640, 480) is cam


def sim_info() -> schema.CameraInfo:
    cam = Camera.from_fov(640, 480, 75.0, 0.108, PITCH, 0.066)
    return schema.CameraInfo(width=cam.width, height=cam.height, K=cam.K.ravel().tolist(), D=[],
                             camera_height_m=cam.height_m, camera_pitch_rad=cam.pitch_rad,
                             camera_forward_m=cam.forward_m)


def test_a_320x240_stream_gives_lane_and_tracker_the_same_camera():
    """The sim publishes 640x480 CameraInfo; a stream resized to 320x240 must mean
    the same K, and the same ground point for the same pixel, to both services."""
    info = sim_info()
    lane = FrameLane(load_params(LANE_DEFAULTS))
    lane.on_camera_info(info)
    lane_cam, scale, _ = lane.detector.geometry(lane.camera, 320, 240)
    assert scale == 1.0  # the lane processes 320 px wide: its processing camera is the stream's
    tracker = FrameTracker("aruco", estimator=None)
    tracker.on_camera_info(info)
    tracker_cam = tracker.camera_for(320, 240)

    assert (lane_cam.width, lane_cam.height) == (tracker_cam.width, tracker_cam.height) == (320, 240)
    assert np.array_equal(lane_cam.K, tracker_cam.K)
    assert tracker_cam.K[0, 2] == 159.5 and tracker_cam.K[1, 2] == 119.5  # (319.5 + 0.5) / 2 - 0.5
    px = np.array([[40.0, 200.0], [160.0, 150.0], [300.0, 230.0]])
    ground_lane, ok_lane = lane_cam.to_ground(px)
    ground_tracker, ok_tracker = tracker_cam.to_ground(px)
    assert ok_lane.all() and ok_tracker.all()
    assert np.array_equal(ground_lane, ground_tracker)
    # ... and it is where the full-size stream's matching pixel looks.
    full, _ = Camera.from_info(info).to_ground((px + 0.5) * 2 - 0.5)
    assert np.allclose(ground_lane, full, atol=1e-9)


def test_the_sims_published_K_and_its_rendering_projection_agree_with_the_ground_model():
    sim = SimCamera(640, 480, 75.0, 0.108, 19.15, 0.066)
    assert np.array_equal(sim.K, intrinsics(640, 480, 75.0))
    assert sim.K[0, 2] == 319.5 and sim.K[1, 2] == 239.5
    # A ground point ahead and to the left of a robot somewhere on the map, through the
    # sim's world-to-camera chain, lands on the pixel the lane's ground model predicts.
    pos, angle = np.array([1.3, 0.0, 0.7]), 0.4
    fwd, left = np.array([math.cos(angle), 0.0, -math.sin(angle)]), np.array([-math.sin(angle), 0.0, -math.cos(angle)])
    ground = np.array([[0.3, 0.05], [0.6, -0.1], [0.9, 0.2]])
    world = pos + ground[:, :1] * fwd + ground[:, 1:] * left
    uv, depth = sim.project(world, pos, angle)
    assert (depth > 0).all()
    assert np.allclose(uv, sim.pinhole.to_image(ground), atol=1e-9)
