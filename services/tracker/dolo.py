"""The DOLO tracker mode: the exported detector in onnxruntime, the leader chosen by association.

    python -m services.tracker dolo --model models/dolo.onnx

Per frame: every detection (dolo.infer.detector: box, class, score, distance and rotation
bins with their probabilities, continuous centre distance, bearing, yaw); the duckiebots go
to association (association.py), which says which one is the leader; everything seen goes
out as sightings (tracker.objects) for the planner's obstacle check and the viewer.

The leader's Target measures what ArUco's does: camera to the rear marker's centre. The
model's distance is to the robot's centre on the ground plane, so the centre is moved back
along the estimated heading by the body's centre-to-rear length (shared/contract.py
LEADER_BODY) and the camera's height above the marker is put back (``rear_point``). The
bearing is the rear point's too. The bins are the model's own (of the centre distance, as it
was trained), with their probabilities.

Stated uncertainty, for the planner's ``fuse``: sigma = base + per-metre x distance for the
distance, fixed for bearing and yaw, each divided by sqrt(score) (estimator.Uncertainty); the
defaults come from the shipped model's evaluation (models/dolo.json).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from services.tracker.association import AssociationParams, Candidate, LeaderAssociation
from services.tracker.estimator import Estimate, Uncertainty
from services.tracker.threads import Threads
from shared import schema
from shared.camera import Camera
from shared.contract import LEADER_BODY, LeaderBody
from shared.ego_motion import CameraMotion

REPO = Path(__file__).resolve().parents[2]


def rear_point(distance_m: float, bearing_rad: float, yaw_rad: float, camera_height_m: float,
               body: LeaderBody = LEADER_BODY) -> tuple[float, float]:
    """(3D distance, bearing) from the camera to the rear marker's centre of a robot whose centre is
    ``distance_m`` away on the ground at ``bearing_rad`` with heading ``yaw_rad`` (relative to ours)."""
    x = distance_m * math.cos(bearing_rad) - body.centre_to_rear_m * math.cos(yaw_rad)
    y = distance_m * math.sin(bearing_rad) - body.centre_to_rear_m * math.sin(yaw_rad)
    return math.sqrt(x * x + y * y + (camera_height_m - body.marker_height_m) ** 2), math.atan2(y, x)


def resolve_model(path: str | Path) -> Path:
    """A model path as given, else relative to the repository (the default works from any directory)."""
    path = Path(path)
    if path.is_absolute() or path.exists():
        return path
    return REPO / path


def hue_saturation_histogram(bgr: np.ndarray, box: np.ndarray, bins: tuple[int, int]) -> Optional[np.ndarray]:
    """The normalised hue x saturation histogram inside a box; None for a box under 2 px."""
    h, w = bgr.shape[:2]
    x0, y0 = max(0, int(box[0])), max(0, int(box[1]))
    x1, y1 = min(w, int(math.ceil(box[2]))), min(h, int(math.ceil(box[3])))
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    hsv = cv2.cvtColor(np.ascontiguousarray(bgr[y0:y1, x0:x1]), cv2.COLOR_BGR2HSV)
    hist = cv2.calcHist([hsv], [0, 1], None, list(bins), [0, 180, 0, 256]).ravel()
    total = float(hist.sum())
    return hist / total if total > 0 else None


class DoloEstimator:
    def __init__(self, detector, leader_class: str = "duckiebot", leader_min_score: float = 0.4,
                 histogram_bins: tuple[int, int] = (16, 8), association: AssociationParams = AssociationParams(),
                 uncertainty: Uncertainty = Uncertainty(0.01, 0.03, 0.0, 0.02, 0.2), edge_margin_px: float = -1.0):
        if leader_class not in detector.names:
            raise ValueError(f"dolo.leader_class {leader_class!r} is not a class of {detector.model_path} "
                             f"(its classes: {', '.join(detector.names)})")
        self.detector = detector
        self.leader_class, self.leader_min_score = leader_class, float(leader_min_score)
        self.histogram_bins = (int(histogram_bins[0]), int(histogram_bins[1]))
        self.association = LeaderAssociation(association)
        self.uncertainty = uncertainty
        self.edge_margin_px = float(edge_margin_px)  # negative: a leader cut by the image's side is measured too

    @classmethod
    def from_params(cls, group: dict) -> "DoloEstimator":
        from dolo.infer.detector import Detector  # onnxruntime: only this mode loads it

        group = dict(group)
        threads = Threads.from_params(group.pop("threads", None))
        model = resolve_model(group.pop("model"))
        detector = Detector(model, threads=max(1, threads.onnx_intra_op),
                            conf_threshold=float(group.pop("conf_threshold")),
                            session_options=threads.onnx_session_options())
        association = AssociationParams.from_params(group.pop("association", None))
        uncertainty = Uncertainty.from_params(group.pop("uncertainty", None))
        bins = group.pop("histogram_bins")
        estimator = cls(detector, leader_class=group.pop("leader_class"),
                        leader_min_score=group.pop("leader_min_score"), histogram_bins=(bins[0], bins[1]),
                        association=association, uncertainty=uncertainty,
                        edge_margin_px=group.pop("edge_margin_px"))
        if group:
            raise ValueError(f"dolo.{', dolo.'.join(sorted(group))}: unknown key in the dolo group")
        return estimator

    def reset(self) -> None:
        self.association.reset()

    def estimate(self, bgr: np.ndarray, camera: Camera, stamp: float = 0.0,
                 motion: Optional[CameraMotion] = None) -> Estimate:
        """``motion``: our camera's motion since the last frame (ego_motion.CameraMotion), None: unknown."""
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) if bgr.ndim == 3 else cv2.cvtColor(bgr, cv2.COLOR_GRAY2RGB)
        camera = camera.scaled_to(rgb.shape[1], rgb.shape[0])
        detections = self.detector.detect(rgb, camera=camera)
        robots = [i for i, d in enumerate(detections)
                  if d.class_name == self.leader_class and d.score >= self.leader_min_score]
        candidates = [Candidate(self._ground(detections[i]), np.asarray(detections[i].box, float),
                                hue_saturation_histogram(bgr, np.asarray(detections[i].box), self.histogram_bins),
                                score=float(detections[i].score))
                      for i in robots]
        decision = self.association.update(candidates, stamp, motion)
        leader = robots[decision.index] if decision.index is not None else None
        sightings = [self._sighting(d, i == leader) for i, d in enumerate(detections)]
        if leader is None:
            return Estimate(found=False, track_id=decision.track_id, track_event=decision.event, sightings=sightings)
        d = detections[leader]
        if d.box[0] <= self.edge_margin_px or d.box[2] >= rgb.shape[1] - self.edge_margin_px:
            # Cut by the image's side (the leader in a bend): the box's centre, and the distance regressed
            # from what is left, are off towards the image's middle. Tracked, but not measured: the planner
            # finishes the bend on its own, as it does when ArUco loses the marker there.
            return Estimate(found=False, track_id=decision.track_id, track_event=decision.event, sightings=sightings)
        distance, bearing = rear_point(d.distance_m, d.bearing_rad, d.yaw_rad, camera.height_m)
        sigma_d, sigma_b, sigma_y = self.uncertainty.sigmas(distance, d.score)
        return Estimate(
            found=True, distance_m=distance, bearing_rad=bearing, yaw_rad=d.yaw_rad, confidence=d.score,
            box=schema.Box(x0=d.box[0], y0=d.box[1], x1=d.box[2], y1=d.box[3], label=d.class_name),
            label=d.class_name, distance_bin=d.distance_bin, distance_bin_probs=list(d.distance_probs),
            rotation_bin=d.rotation_bin, rotation_bin_probs=list(d.rotation_probs),
            distance_sigma_m=sigma_d, bearing_sigma_rad=sigma_b, yaw_sigma_rad=sigma_y,
            track_id=decision.track_id, track_event=decision.event, sightings=sightings,
        )

    @staticmethod
    def _ground(d) -> np.ndarray:
        return np.array([d.distance_m * math.cos(d.bearing_rad), d.distance_m * math.sin(d.bearing_rad)])

    def _sighting(self, d, is_leader: bool) -> schema.Sighting:
        x, y = self._ground(d)
        return schema.Sighting(label=d.class_name, score=min(1.0, max(0.0, d.score)),
                               box=schema.Box(x0=d.box[0], y0=d.box[1], x1=d.box[2], y1=d.box[3], label=d.class_name),
                               distance_m=max(0.0, d.distance_m), bearing_rad=d.bearing_rad, x_m=float(x), y_m=float(y),
                               yaw_rad=d.yaw_rad, is_leader=is_leader)
