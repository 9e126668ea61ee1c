"""The ArUco tracker: find the leader's rear marker, then its pose by IPPE.

Detection uses OpenCV's ``ArucoDetector`` (DICT_4X4_50, sub-pixel corners,
then ``edges.refine_corners`` from the marker's whole outer edges) and
looks first in a window around where the marker was last frame, which is far
cheaper than the whole image; it falls back to the whole image when the window
has nothing. Pose comes from ``pose.solve_candidates`` (both IPPE solutions) and
``pose.choose`` (reprojection error, then continuity with the last yaw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

from services.tracker import pose
from services.tracker.edges import refine_corners
from services.tracker.estimator import Estimate, Uncertainty
from shared.camera import Camera
from shared.contract import LEADER_MARKER

DICTIONARIES = {"DICT_4X4_50": cv2.aruco.DICT_4X4_50}


@dataclass
class _Track:
    """What the last frame left behind for this one."""

    corners: np.ndarray  # (4, 2) px
    yaw_rad: float
    stamp: float


def detector_parameters(settings: dict) -> cv2.aruco.DetectorParameters:
    """DetectorParameters from the YAML's ``detector`` group (names as in OpenCV)."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    for name, value in settings.items():
        if not hasattr(params, name):
            raise ValueError(f"detector.{name}: not an OpenCV ArUco DetectorParameters field")
        setattr(params, name, value)
    return params


class ArucoEstimator:
    # The marker defaults to the one the sim puts on the leader (shared/contract.py).
    def __init__(self, marker_id: int = LEADER_MARKER.id, marker_size_m: float = LEADER_MARKER.size_m, *,
                 dictionary: str = LEADER_MARKER.dictionary, detector: Optional[dict] = None,
                 roi_margin: float = 1.5, roi_min_px: int = 48, continuity_s: float = 0.5,
                 confidence_side_px: float = 30.0, confidence_error_px: float = 1.0, edge_refine: bool = True,
                 upright: bool = True, disambiguation: pose.Disambiguation = pose.Disambiguation(),
                 uncertainty: Uncertainty = Uncertainty()):
        if dictionary not in DICTIONARIES:
            raise ValueError(f"dictionary {dictionary!r} unknown; known: {', '.join(DICTIONARIES)}")
        if marker_size_m <= 0:
            raise ValueError(f"marker size must be positive, got {marker_size_m}")
        self.marker_id = int(marker_id)
        self.marker_size_m = float(marker_size_m)
        self._detector = cv2.aruco.ArucoDetector(
            cv2.aruco.getPredefinedDictionary(DICTIONARIES[dictionary]), detector_parameters(detector or {})
        )
        self.roi_margin = roi_margin
        self.roi_min_px = roi_min_px
        self.continuity_s = continuity_s
        self.confidence_side_px = confidence_side_px
        self.confidence_error_px = confidence_error_px
        self.disambiguation = disambiguation
        self.edge_refine = edge_refine
        self.upright = upright
        self.uncertainty = uncertainty
        self._track: Optional[_Track] = None
        self.windowed_hits = 0  # frames answered from the window alone (diagnostics, benchmarks)

    @classmethod
    def from_params(cls, params: dict) -> "ArucoEstimator":
        """From defaults.yaml's ``aruco`` group. A marker key left null there is
        the contract's (shared/contract.py); ``threads`` is the node's business."""
        p = {key: value for key, value in params.items() if key != "threads"}
        for key in ("marker_id", "marker_size_m", "dictionary"):
            if key in p and p[key] is None:
                del p[key]
        rule = p.pop("disambiguation", {}) or {}
        uncertainty = Uncertainty.from_params(p.pop("uncertainty", None))
        return cls(disambiguation=pose.Disambiguation(**rule), uncertainty=uncertainty, **p)

    def reset(self) -> None:
        self._track = None

    # detection

    def _find(self, gray: np.ndarray, offset=(0, 0)) -> Optional[np.ndarray]:
        """Corners (4, 2) of our marker in ``gray``, shifted by ``offset``; None if absent."""
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None:
            return None
        ours = [c.reshape(4, 2) for c, i in zip(corners, ids.reshape(-1)) if int(i) == self.marker_id]
        if not ours:
            return None
        # Two of the same id should not happen; the biggest is the nearest, so the leader.
        best = max(ours, key=lambda c: cv2.contourArea(c.astype(np.float32)))
        return best.astype(np.float64) + np.asarray(offset, dtype=np.float64)

    def _window(self, shape) -> Optional[tuple[int, int, int, int]]:
        if self._track is None or self.roi_margin <= 0:  # roi_margin 0: whole frame every time
            return None
        c = self._track.corners
        x0, y0 = c.min(axis=0)
        x1, y1 = c.max(axis=0)
        grow = max(self.roi_margin * max(x1 - x0, y1 - y0), self.roi_min_px / 2)
        h, w = shape[:2]
        box = (int(max(0, x0 - grow)), int(max(0, y0 - grow)), int(min(w, x1 + grow + 1)), int(min(h, y1 + grow + 1)))
        return box if box[2] > box[0] and box[3] > box[1] else None

    def detect(self, gray: np.ndarray) -> Optional[np.ndarray]:
        window = self._window(gray.shape)
        if window is not None:
            x0, y0, x1, y1 = window
            found = self._find(gray[y0:y1, x0:x1], (x0, y0))
            if found is not None:
                self.windowed_hits += 1
                return found
        return self._find(gray)

    # pose

    def estimate(self, bgr: np.ndarray, camera: Camera, stamp: float = 0.0, motion=None) -> Estimate:
        # ``motion`` is not used: one marker, measured afresh each frame, needs no prediction.
        if self._track is not None and not (0.0 <= stamp - self._track.stamp <= self.continuity_s):
            self._track = None  # too old, or time went backwards (a new episode)
        gray = bgr if bgr.ndim == 2 else cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        camera = camera.scaled_to(gray.shape[1], gray.shape[0])
        corners = self.detect(gray)
        if corners is None:
            return Estimate(found=False)
        if self.edge_refine:
            corners = refine_corners(gray, corners)
        candidates = pose.solve_candidates(corners, self.marker_size_m, camera.K, camera.dist_coeffs,
                                            camera.pitch_rad)
        if self.upright and not camera.distorted:
            # Hold the marker upright (see pose.refine_upright); each IPPE solution seeds one fit.
            fitted = [pose.refine_upright(c, corners, self.marker_size_m, camera.K, camera.pitch_rad)
                      for c in candidates]
            fitted = sorted((f for f in fitted if f is not None), key=lambda c: c.reprojection_error_px)
            candidates = fitted or candidates
        if not candidates:
            return Estimate(found=False)
        previous = self._track.yaw_rad if self._track is not None else None
        chosen, ambiguous = pose.choose(candidates, previous, self.disambiguation)
        self._track = _Track(corners, chosen.yaw_rad, stamp)
        confidence = self._confidence(corners, chosen.reprojection_error_px, ambiguous)
        sigma_d, sigma_b, sigma_y = self.uncertainty.sigmas(chosen.distance_m, confidence)
        return Estimate(
            found=True, distance_m=chosen.distance_m, bearing_rad=chosen.bearing_rad, yaw_rad=chosen.yaw_rad,
            confidence=confidence, corners=corners.tolist(), reprojection_error_px=chosen.reprojection_error_px,
            ambiguous=ambiguous, distance_sigma_m=sigma_d, bearing_sigma_rad=sigma_b, yaw_sigma_rad=sigma_y,
        )

    def _confidence(self, corners: np.ndarray, error_px: float, ambiguous: bool) -> float:
        """A heuristic in [0, 1]: small markers and poor fits are less trustworthy,
        and an ambiguous yaw costs a fifth."""
        side = float(np.mean(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1)))
        size_term = min(1.0, side / self.confidence_side_px)
        fit_term = math.exp(-((error_px / self.confidence_error_px) ** 2))
        return size_term * fit_term * (0.8 if ambiguous else 1.0)
