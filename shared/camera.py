"""The one pinhole camera model: intrinsics, mounting, and projection both ways.

Every service that turns pixels into metres (lane, trackers) and the sim that
turns metres into pixels use this, so a pixel means the same thing everywhere.

Pixels: a pixel's centre sits on integer coordinates, so an image ``w`` wide
spans -0.5 .. w - 0.5 and its centre is at (w - 1) / 2. Resizing an image by
``s`` then maps u to (u + 0.5) * s - 0.5, which is what ``scaled`` does to K.

Frames: the camera frame is OpenCV's (x right, y down, z forward along the
optical axis). The robot frame has x forward, y left, z up, its origin on the
ground under the axle centre; the camera sits ``forward_m`` ahead of it and
``height_m`` above the ground, pitched down by ``pitch_rad``, with no roll or
yaw, as a Duckiebot's camera is mounted.

numpy only at import time: the sim's environment (numpy 1.23, no OpenCV) loads
this. Lens distortion (plumb bob) needs OpenCV, which is imported only for a
camera that has some; the sim's has none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def intrinsics(width: int, height: int, fov_y_deg: float) -> np.ndarray:
    """K of an OpenGL gluPerspective(fov_y) camera rendering ``width`` x ``height``.

    Square pixels; the principal point is the image centre, which OpenGL puts
    on pixel edges (NDC -1..1 spans the whole image), so half a pixel in from
    ``width / 2`` in our pixel-centre convention.
    """
    f = (height / 2.0) / math.tan(math.radians(fov_y_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0 - 0.5],
                     [0.0, f, height / 2.0 - 0.5],
                     [0.0, 0.0, 1.0]])


def level_from_camera(pitch_rad: float) -> np.ndarray:
    """Rotation taking camera-frame vectors to the level frame (x right, y down
    along gravity, z forward on the ground plane); pitch > 0 looks down.

    The optical axis (0, 0, 1) maps to (0, sin p, cos p): forward and down.
    """
    c, s = math.cos(pitch_rad), math.sin(pitch_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    K: np.ndarray  # (3, 3)
    D: np.ndarray  # (n,) plumb-bob distortion, empty (or all zero) for none
    height_m: float  # optical centre above the ground
    pitch_rad: float  # downward tilt of the optical axis
    forward_m: float = 0.0  # optical centre ahead of the axle centre

    @classmethod
    def from_info(cls, info) -> "Camera":
        """From a schema.CameraInfo (or anything with its fields)."""
        return cls(int(info.width), int(info.height), np.asarray(info.K, np.float64).reshape(3, 3),
                   np.asarray(info.D, np.float64), float(info.camera_height_m), float(info.camera_pitch_rad),
                   float(info.camera_forward_m))

    @classmethod
    def from_fov(cls, width: int, height: int, fov_y_deg: float, height_m: float, pitch_rad: float,
                 forward_m: float = 0.0) -> "Camera":
        """A distortion-free rendering camera (the sim's), from its vertical field of view."""
        return cls(int(width), int(height), intrinsics(width, height, fov_y_deg), np.zeros(0), float(height_m),
                   float(pitch_rad), float(forward_m))

    @property
    def distorted(self) -> bool:
        return bool(self.D.size and np.any(self.D))

    @property
    def dist_coeffs(self):
        """D as OpenCV's calls want it: None when there is no distortion."""
        return self.D if self.distorted else None

    # --- another image size ---------------------------------------------------

    def scaled(self, sx: float, sy: float) -> "Camera":
        """The same camera seeing an image resized by (sx, sy)."""
        K = self.K.copy()
        K[0] *= sx
        K[1] *= sy
        # Pixel centres move with the resize: (u + 0.5) * s - 0.5.
        K[0, 2] += 0.5 * sx - 0.5
        K[1, 2] += 0.5 * sy - 0.5
        return Camera(round(self.width * sx), round(self.height * sy), K, self.D, self.height_m, self.pitch_rad,
                      self.forward_m)

    def scaled_to(self, width: int, height: int) -> "Camera":
        """The same camera for an image of ``width`` x ``height`` (a resized stream)."""
        if (width, height) == (self.width, self.height):
            return self
        return self.scaled(width / self.width, height / self.height)

    # --- pixels to the world ----------------------------------------------------

    def normalized(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) pixels to (N, 2) normalised image coordinates, undistorted."""
        pts = np.asarray(pixels, np.float64).reshape(-1, 2)
        if self.distorted:
            import cv2  # only a real lens needs it; the sim's camera has none

            return cv2.undistortPoints(pts.reshape(-1, 1, 2), self.K, self.D).reshape(-1, 2)
        return np.column_stack(((pts[:, 0] - self.K[0, 2]) / self.K[0, 0], (pts[:, 1] - self.K[1, 2]) / self.K[1, 1]))

    def to_ground(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) pixels to (N, 2) ground points in the robot frame, and a mask of
        the pixels whose ray meets the ground (below the horizon)."""
        n = self.normalized(pixels)
        xn, yn = n[:, 0], n[:, 1]
        s, c = math.sin(self.pitch_rad), math.cos(self.pitch_rad)
        down = s + yn * c  # the ray's downward component per unit depth
        ok = down > 1e-6
        t = np.where(ok, self.height_m / np.where(ok, down, 1.0), 0.0)
        ground = np.column_stack((t * (c - yn * s) + self.forward_m, -t * xn))
        return ground, ok

    def bearing(self, pixels: np.ndarray) -> np.ndarray:
        """(N,) direction of each pixel's ray in the ground plane, seen from the
        camera, radians, + to the LEFT (the trackers' bearing convention)."""
        n = self.normalized(pixels)
        s, c = math.sin(self.pitch_rad), math.cos(self.pitch_rad)
        # The ray (xn, yn, 1) in the level frame is (xn, ., c - s * yn); left is -x.
        return np.arctan2(-n[:, 0], c - s * n[:, 1])

    def row_at_distance(self, distance_m: float) -> float:
        """Image row (undistorted) where the ground lies ``distance_m`` ahead of the camera."""
        below = math.atan2(self.height_m, distance_m)  # ray angle below the horizontal
        return float(self.K[1, 2] + self.K[1, 1] * math.tan(below - self.pitch_rad))

    # --- the world to pixels ----------------------------------------------------

    def ground_to_camera(self, ground: np.ndarray) -> np.ndarray:
        """(N, 2) ground points (robot frame) to (N, 3) camera-frame points."""
        g = np.asarray(ground, np.float64).reshape(-1, 2)
        s, c = math.sin(self.pitch_rad), math.cos(self.pitch_rad)
        x, y = g[:, 0] - self.forward_m, g[:, 1]
        return np.column_stack((-y, -x * s + self.height_m * c, x * c + self.height_m * s))

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) camera-frame points to ((N, 2) pixels, (N,) depth along the optical axis).

        A point on the camera's plane (depth ~0) is divided by 1e-9 instead of
        0; callers drop points behind the camera by their depth.
        """
        cam = np.asarray(points, dtype=float).reshape(-1, 3)
        depth = cam[:, 2]
        if self.distorted:
            import cv2  # only a real lens needs it; the sim's camera has none

            px, _ = cv2.projectPoints(cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.D)
            return px.reshape(-1, 2), depth
        safe = np.where(np.abs(depth) < 1e-9, 1e-9, depth)
        uv = (cam[:, :2] / safe[:, None]) * np.array([self.K[0, 0], self.K[1, 1]]) + self.K[:2, 2]
        return uv, depth

    def to_image(self, ground: np.ndarray) -> np.ndarray:
        """(N, 2) ground points (robot frame) to (N, 2) pixels."""
        return self.project(self.ground_to_camera(ground))[0]
