"""Test helper: images of a marker at a known pose, for geometry tests and speed checks.

Not a simulator: a flat marker (with a white quiet zone) warped into a plain
image by an exact pinhole projection, supersampled so edges are anti-aliased
like a rendered frame. The accuracy acceptance tests use real sim frames.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from shared.camera import Camera, level_from_camera
from shared.contract import LEADER_MARKER

# The Duckietown simulator's camera: 640x480, 75 degree vertical field of view,
# 0.108 m above the floor, pitched 19.15 degrees down.
SIM_WIDTH, SIM_HEIGHT, SIM_FOV_Y_DEG = 640, 480, 75.0
SIM_CAMERA_HEIGHT_M, SIM_PITCH_RAD = 0.108, math.radians(19.15)


def sim_like_camera(width: int = SIM_WIDTH, height: int = SIM_HEIGHT) -> Camera:
    return Camera.from_fov(width, height, SIM_FOV_Y_DEG, SIM_CAMERA_HEIGHT_M, SIM_PITCH_RAD)


def marker_rotation_level(yaw_rad: float) -> np.ndarray:
    """Marker-to-level rotation of a rear marker on a leader with relative yaw.

    Columns are the marker's x (leader's right), y (up) and z (backwards, out of
    the rear face) axes in the level frame (x right, y down, z forward).
    """
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, 0.0, s], [0.0, -1.0, 0.0], [s, 0.0, -c]])


def marker_pose_camera(distance_m: float, bearing_rad: float, yaw_rad: float, drop_m: float,
                       pitch_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) marker-to-camera for a marker ``distance_m`` away (straight line),
    at ``bearing_rad`` (+ left) and ``drop_m`` below the camera's height."""
    ground = math.sqrt(max(distance_m ** 2 - drop_m ** 2, 1e-9))
    t_level = np.array([-ground * math.sin(bearing_rad), drop_m, ground * math.cos(bearing_rad)])
    camera_from_level = level_from_camera(pitch_rad).T
    return camera_from_level @ marker_rotation_level(yaw_rad), camera_from_level @ t_level


def marker_texture(marker_id: int, cells_px: int = 40, quiet_cells: int = 1) -> np.ndarray:
    """A marker of the leader's dictionary (DICT_4X4_50: 6 cells with its black
    border) inside a white margin."""
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, LEADER_MARKER.dictionary))
    marker = cv2.aruco.generateImageMarker(dictionary, marker_id, 6 * cells_px)
    pad = quiet_cells * cells_px
    return cv2.copyMakeBorder(marker, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)


def render_marker(camera: Camera, distance_m: float, bearing_rad: float, yaw_rad: float, *,
                  marker_id: int = LEADER_MARKER.id, size_m: float = LEADER_MARKER.size_m, drop_m: float = 0.0,
                  background: int = 110, image: np.ndarray | None = None, supersample: int = 4) -> np.ndarray:
    """A bgr image with the marker drawn at that pose (onto ``image`` if given)."""
    R, t = marker_pose_camera(distance_m, bearing_rad, yaw_rad, drop_m, camera.pitch_rad)
    texture = marker_texture(marker_id)
    side_px = texture.shape[0]
    # The texture's outer square is the marker plus its quiet zone: 8 cells for 6.
    half = size_m / 2 * 8 / 6
    outer = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]])
    rvec, _ = cv2.Rodrigues(R)
    projected, _ = cv2.projectPoints(outer, rvec, t, camera.K, camera.dist_coeffs)
    # Pixel centres sit on integer coordinates: a low-res pixel i spans
    # supersampled pixels [i*s, (i+1)*s), so its centre is at i*s + (s-1)/2; the
    # texture's outer edges are at -0.5 and side-0.5.
    dst = projected.reshape(4, 2) * supersample + (supersample - 1) / 2
    e = side_px - 0.5
    src = np.array([[-0.5, -0.5], [e, -0.5], [e, e], [-0.5, e]], dtype=np.float32)
    H = cv2.getPerspectiveTransform(src, dst.astype(np.float32))
    big_size = (camera.width * supersample, camera.height * supersample)
    warped = cv2.warpPerspective(texture, H, big_size, flags=cv2.INTER_LINEAR, borderValue=0)
    mask = cv2.warpPerspective(np.full_like(texture, 255), H, big_size, flags=cv2.INTER_NEAREST, borderValue=0)
    ink = cv2.resize(warped, (camera.width, camera.height), interpolation=cv2.INTER_AREA).astype(np.float64)
    coverage = cv2.resize(mask, (camera.width, camera.height), interpolation=cv2.INTER_AREA) / 255.0
    if image is None:
        image = np.full((camera.height, camera.width, 3), background, np.uint8)
    # Blend by pixel coverage so the marker's outline is anti-aliased; ``ink`` is
    # already weighted by coverage (the warp's outside is 0).
    out = image.astype(np.float64) * (1 - coverage[..., None]) + ink[..., None]
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
