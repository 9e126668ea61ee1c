"""The simulator's camera as a pinhole model: intrinsics, mounting, projection.

gym-duckietown renders with gluPerspective(fov_y) and a modelview of
R_x(pitch) . T(0, 0, forward) . LookAt(eye at cur_pos + height, along the
heading): the optical centre sits ``forward_m`` ahead of the axle centre and
``height_m`` above the floor, tilted down by ``pitch``. We rebuild exactly that
so projected ground truth lands on the rendered pixels.

Points are simulator coordinates [x, y_up, z]; the camera frame is OpenCV's
(x right, y down, z forward). The pinhole part (K, its pixel-centre convention,
projecting camera points to pixels) is shared.camera's, the model lane and
trackers read back from the CameraInfo the sim publishes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Optional

import numpy as np

from shared.camera import Camera


@dataclass(frozen=True)
class CameraModel:
    width: int
    height: int
    fov_y_deg: float
    height_m: float
    pitch_deg: float
    forward_m: float

    @cached_property
    def pinhole(self) -> Camera:
        """The same camera as shared.camera sees it (what CameraInfo carries)."""
        return Camera.from_fov(self.width, self.height, self.fov_y_deg, self.height_m, math.radians(self.pitch_deg),
                               self.forward_m)

    @property
    def K(self) -> np.ndarray:
        return self.pinhole.K.copy()

    def centre(self, pos: np.ndarray, angle: float) -> np.ndarray:
        """Optical centre in simulator coordinates for a robot at (pos, angle)."""
        return np.array([pos[0] + self.forward_m * math.cos(angle), self.height_m,
                         pos[2] - self.forward_m * math.sin(angle)])

    def world_to_camera(self, pos: np.ndarray, angle: float) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) with p_cam = R @ p_sim + t, OpenCV camera frame."""
        fwd = np.array([math.cos(angle), 0.0, -math.sin(angle)])
        right = np.array([math.sin(angle), 0.0, math.cos(angle)])
        up = np.array([0.0, 1.0, 0.0])
        p = math.radians(self.pitch_deg)
        # Level camera axes, then pitch down about the right axis.
        z_axis = math.cos(p) * fwd - math.sin(p) * up  # optical axis, looking down
        y_axis = -(math.cos(p) * up + math.sin(p) * fwd)  # image down
        R = np.stack([right, y_axis, z_axis])
        t = -R @ self.centre(pos, angle)
        return R, t

    def project(self, points: np.ndarray, pos: np.ndarray, angle: float) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) simulator points -> ((N, 2) pixels, (N,) depth along the optical axis)."""
        R, t = self.world_to_camera(pos, angle)
        return self.pinhole.project(np.asarray(points, dtype=float) @ R.T + t)

    def box(self, points: np.ndarray, pos: np.ndarray, angle: float,
            min_depth: float = 0.02, min_side_px: float = 2.0) -> Optional[tuple[float, float, float, float]]:
        """Image box (x0, y0, x1, y1) of a 3D point set, clipped to the image;
        None when it is behind the camera or out of view."""
        uv, depth = self.project(points, pos, angle)
        front = depth > min_depth
        if not front.any():
            return None
        uv = uv[front]
        x0, y0 = uv.min(axis=0)
        x1, y1 = uv.max(axis=0)
        if not front.all():
            # Part of the object is behind the camera: it spans out of the
            # frame on the side its in-front part points to, so widen to the edges.
            x0, x1, y1 = min(x0, 0.0), max(x1, self.width - 1.0), max(y1, self.height - 1.0)
        x0, x1 = max(x0, 0.0), min(x1, self.width - 1.0)
        y0, y1 = max(y0, 0.0), min(y1, self.height - 1.0)
        if x1 - x0 < min_side_px or y1 - y0 < min_side_px:
            return None
        return float(x0), float(y0), float(x1), float(y1)
