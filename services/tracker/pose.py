"""Pose of a square marker from its four image corners: both IPPE solutions, the
choice between them, and the conversion to the follower's frame.

Frames. OpenCV's camera frame has x right, y down, z forward along the optical
axis. The Duckiebot's camera is pitched down, so we first rotate into a "level"
camera frame (x right, y down along gravity, z forward on the ground plane);
bearing and yaw are angles in that ground plane, positive to the LEFT
(counter-clockwise seen from above), which is our convention everywhere.

Marker frame (what SOLVEPNP_IPPE_SQUARE expects): corners in ArUco order
top-left, top-right, bottom-right, bottom-left at (-s/2, s/2), (s/2, s/2),
(s/2, -s/2), (-s/2, -s/2); x right, y up, z out of the printed face. The marker
sits on the leader's REAR face, so its z axis points backwards out of the
leader: the leader's heading is -z. A leader driving straight ahead of us, seen
from behind, has relative yaw 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import cv2
import numpy as np

from shared.camera import level_from_camera


def marker_object_points(size_m: float) -> np.ndarray:
    """The marker's corners in its own frame, in the order IPPE_SQUARE requires."""
    h = size_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]], dtype=np.float64)


@dataclass
class Candidate:
    """One pose hypothesis for the marker, already in our terms."""

    R: np.ndarray  # marker-to-camera rotation, 3x3
    t: np.ndarray  # marker centre in the camera frame, metres, (3,)
    reprojection_error_px: float  # RMS over the 4 corners
    distance_m: float  # camera to marker centre, straight line
    bearing_rad: float  # direction of the marker centre, + left
    yaw_rad: float  # leader heading relative to the follower, + turned left


def to_follower_frame(R: np.ndarray, t: np.ndarray, pitch_rad: float) -> tuple[float, float, float]:
    """(distance, bearing, yaw) of a marker pose given in the camera frame."""
    level = level_from_camera(pitch_rad)
    t_level = level @ np.asarray(t, dtype=np.float64).reshape(3)
    # Left is -x in the level frame, forward is +z.
    bearing = math.atan2(-t_level[0], t_level[2])
    # The whole rotation matrix, not one Rodrigues component: the leader's heading
    # is the marker's -z axis; project it onto the ground plane.
    heading = level @ -np.asarray(R, dtype=np.float64)[:, 2]
    yaw = math.atan2(-heading[0], heading[2])
    return float(np.linalg.norm(t_level)), bearing, yaw


# IPPE degenerates on an exactly fronto-parallel square (NaN, or a rotation that
# reprojects tens of pixels off); a real fit is within a pixel or two.
MAX_PLAUSIBLE_ERROR_PX = 4.0


def _candidates(object_points, image_points, K, D, flags, pitch_rad) -> list[Candidate]:
    n, rvecs, tvecs, errors = cv2.solvePnPGeneric(object_points, image_points, K, D, flags=flags)
    errors = np.asarray(errors, dtype=np.float64).reshape(-1) if errors is not None else np.zeros(int(n))
    out = []
    for i in range(int(n)):
        rvec, t = np.asarray(rvecs[i]).reshape(3), np.asarray(tvecs[i]).reshape(3)
        error = float(errors[i])
        if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(t)) and math.isfinite(error)):
            continue
        if t[2] <= 0 or error > MAX_PLAUSIBLE_ERROR_PX:  # behind the camera, or a degenerate fit
            continue
        R, _ = cv2.Rodrigues(rvec)
        distance, bearing, yaw = to_follower_frame(R, t, pitch_rad)
        out.append(Candidate(R, t, error, distance, bearing, yaw))
    return out


def solve_candidates(corners_px: np.ndarray, size_m: float, K: np.ndarray, D: Optional[np.ndarray],
                     pitch_rad: float) -> list[Candidate]:
    """Every plausible IPPE solution (normally two), best reprojection first.

    Falls back to SQPNP's single global optimum when IPPE degenerates.
    """
    object_points = marker_object_points(size_m)
    image_points = np.asarray(corners_px, dtype=np.float64).reshape(4, 1, 2)
    candidates = _candidates(object_points, image_points, K, D, cv2.SOLVEPNP_IPPE_SQUARE, pitch_rad)
    if not candidates:
        candidates = _candidates(object_points, image_points, K, D, cv2.SOLVEPNP_SQPNP, pitch_rad)
    candidates.sort(key=lambda c: c.reprojection_error_px)
    return candidates


def _angle_diff(a: float, b: float) -> float:
    return abs(math.atan2(math.sin(a - b), math.cos(a - b)))


@dataclass(frozen=True)
class Disambiguation:
    """When the second IPPE solution counts as a real alternative to the first.

    A likelihood-ratio test: with corners jittered by ``corner_noise_px`` (one
    sigma, per coordinate), the worse solution is rejected when its summed
    squared residual over the 8 corner coordinates exceeds the best's by more
    than ``clear_chi2`` sigma^2. Below that the gap is what noise alone makes.
    """

    corner_noise_px: float = 0.3
    clear_chi2: float = 9.0

    def is_clear(self, best_rms_px: float, second_rms_px: float) -> bool:
        gap = 8.0 * (second_rms_px ** 2 - best_rms_px ** 2)  # RMS over 8 coordinates -> sum of squares
        return gap > self.clear_chi2 * self.corner_noise_px ** 2


def choose(candidates: Sequence[Candidate], previous_yaw: Optional[float],
           rule: Disambiguation = Disambiguation()) -> tuple[Candidate, bool]:
    """The candidate to believe, and whether the choice was ambiguous.

    A marker seen nearly square-on (or small) has two solutions with almost the
    same reprojection error whose yaws mirror each other about the line of
    sight; the error alone is then a coin toss decided by pixel noise. In that
    case prefer the one continuing the previous estimate, and with no previous
    estimate the one with the smaller |yaw| relative to the follower, because a
    follower is behind its leader, mostly heading the same way.
    """
    if not candidates:
        raise ValueError("no pose candidates to choose from")
    best = candidates[0]
    if len(candidates) == 1:
        return best, False
    second = candidates[1]
    if rule.is_clear(best.reprojection_error_px, second.reprojection_error_px):
        return best, False
    if previous_yaw is not None:
        pick = min(candidates[:2], key=lambda c: _angle_diff(c.yaw_rad, previous_yaw))
    else:
        pick = min(candidates[:2], key=lambda c: abs(c.yaw_rad))
    return pick, True


def upright_rotation_level(yaw_rad: float) -> np.ndarray:
    """Marker-to-level rotation of an upright rear marker on a leader with this yaw.

    Columns: the marker's x (leader's right), y (up) and z (out of the rear face).
    """
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, 0.0, s], [0.0, -1.0, 0.0], [s, 0.0, -c]])


def _project_upright(params: np.ndarray, object_points: np.ndarray, K: np.ndarray,
                     camera_from_level: np.ndarray) -> np.ndarray:
    """(n, 4) parameter sets (yaw, tx, ty, tz) -> (n, 4, 2) pixels, no distortion."""
    c, s = np.cos(params[:, 0]), np.sin(params[:, 0])
    # Rows of upright_rotation_level for every yaw at once: (n, 3, 3).
    R_level = np.zeros((len(params), 3, 3))
    R_level[:, 0, 0], R_level[:, 0, 2] = c, s
    R_level[:, 1, 1] = -1.0
    R_level[:, 2, 0], R_level[:, 2, 2] = s, -c
    R = camera_from_level[None] @ R_level
    points = np.einsum("nij,kj->nki", R, object_points) + params[:, None, 1:]
    uv = points[..., :2] / points[..., 2:3]
    return uv * np.array([K[0, 0], K[1, 1]]) + np.array([K[0, 2], K[1, 2]])


def refine_upright(candidate: Candidate, corners_px: np.ndarray, size_m: float, K: np.ndarray,
                   pitch_rad: float, iterations: int = 6) -> Optional[Candidate]:
    """The candidate re-fitted with the marker held upright: 4 unknowns (yaw and
    position) instead of 6.

    The leader drives on flat ground and the marker is mounted vertically, so
    its roll and pitch are known. A free IPPE fit spends the corners' noise on
    those two angles as well and its yaw suffers; with them fixed the yaw noise
    roughly halves beyond half a metre. Gauss-Newton with a numeric Jacobian,
    started from the IPPE pose; distortion-free projection (the sim's camera).
    """
    object_points = marker_object_points(size_m)
    camera_from_level = level_from_camera(pitch_rad).T
    target = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    p = np.array([candidate.yaw_rad, *candidate.t], dtype=np.float64)
    steps = np.diag([1e-5, 1e-6, 1e-6, 1e-6])
    for _ in range(iterations):
        batch = np.vstack([p, p + steps])  # (5, 4): the point and one nudge per unknown
        projected = _project_upright(batch, object_points, K, camera_from_level)
        residual = (projected[0] - target).ravel()
        J = ((projected[1:] - projected[0]).reshape(4, 8) / np.diag(steps)[:, None]).T  # (8, 4)
        delta = np.linalg.lstsq(J, -residual, rcond=None)[0]
        p = p + delta
        if np.abs(delta).max() < 1e-9:
            break
    if not np.all(np.isfinite(p)) or p[3] <= 0:
        return None
    residual = _project_upright(p[None], object_points, K, camera_from_level)[0] - target
    error = float(np.sqrt(np.mean(residual ** 2)))
    R = camera_from_level @ upright_rotation_level(p[0])
    distance, bearing, yaw = to_follower_frame(R, p[1:], pitch_rad)
    return Candidate(R, p[1:].copy(), error, distance, bearing, yaw)
