"""Ground projection: image pixels to points on the floor, for a pitched pinhole camera.

Robot frame: x forward, y left, z up, origin on the ground under the axle
centre (the point lane truth is measured at). The camera sits ``height`` above
the ground and ``forward`` ahead of the origin, pitched down by ``pitch``, with
no roll or yaw, which is how a Duckiebot's camera is mounted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    K: np.ndarray  # (3, 3)
    D: np.ndarray  # (n,) plumb-bob distortion, empty for none
    height_m: float
    pitch_rad: float
    forward_m: float = 0.0

    @classmethod
    def from_info(cls, info) -> "Camera":
        """From a schema.CameraInfo (or anything with its fields)."""
        return cls(int(info.width), int(info.height), np.asarray(info.K, np.float64).reshape(3, 3),
                   np.asarray(info.D, np.float64), float(info.camera_height_m), float(info.camera_pitch_rad),
                   float(info.camera_forward_m))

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

    def row_at_distance(self, distance_m: float) -> float:
        """Image row (undistorted) where the ground lies ``distance_m`` ahead of the camera."""
        below = math.atan2(self.height_m, distance_m)  # ray angle below the horizontal
        return float(self.K[1, 2] + self.K[1, 1] * math.tan(below - self.pitch_rad))

    def normalized(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) pixels to (N, 2) normalised image coordinates, undistorted."""
        pts = np.asarray(pixels, np.float64).reshape(-1, 2)
        if self.D.size and np.any(self.D):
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

    def to_image(self, ground: np.ndarray) -> np.ndarray:
        """(N, 2) ground points (robot frame) to (N, 2) pixels; for drawing only."""
        g = np.asarray(ground, np.float64).reshape(-1, 2)
        s, c = math.sin(self.pitch_rad), math.cos(self.pitch_rad)
        x, y = g[:, 0] - self.forward_m, g[:, 1]
        # Camera coordinates (x right, y down, z forward) of the ground point.
        xc, yc, zc = -y, -x * s + self.height_m * c, x * c + self.height_m * s
        obj = np.column_stack((xc, yc, zc)).reshape(-1, 1, 3)
        px, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), self.K, self.D if self.D.size else None)
        return px.reshape(-1, 2)
