"""Table III's precision and recall, and the continuous errors, over detections matched to the truth.

How (this is the definition our Table III uses):
- Detections at the operating threshold (score >= 0.25, ``dolo.infer.detector.CONF_THRESHOLD``), after NMS.
- Per image and class, detections in falling score order each take the unmatched true box of the same
  class with the highest IoU, if that IoU is >= 0.5 (the COCO/YOLOv5 greedy rule at IoU 0.5).
- Class P = matched / detections, class R = matched / true boxes, over all images of the split.
- Bins: over the matched pairs whose true bin is known, the 5x5 confusion matrix (rows true, columns
  predicted); P and R are macro averages over the bins that occur in the truth (a bin never predicted
  has precision 0), as scikit-learn's ``average="macro"`` over the labels present.
- The bins are also read off the continuous heads (``shared.bins`` of the predicted metres and yaw) and
  scored the same way, to show which a tracker should trust.
- Continuous errors over the matched pairs with a known truth: |distance| (m), and the wrapped
  angle difference for yaw and bearing (degrees); medians and 90th percentiles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dolo.evaluate.groundtruth import ImageTruth
from dolo.train import augment
from shared import bins

IOU_MATCH = 0.5
N_BINS = 5
C = augment.COL


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 4) x (M, 4) x0 y0 x1 y1 -> (N, M) IoU."""
    a, b = np.asarray(a, float).reshape(-1, 4), np.asarray(b, float).reshape(-1, 4)
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-9)


def match_image(truth: ImageTruth, dets: list) -> list[tuple[int, int]]:
    """[(detection index, truth index)] by the greedy rule above; ``dets`` are Detection objects."""
    if not dets or not len(truth.rows):
        return []
    boxes = np.array([d.box for d in dets])
    ious = box_iou(boxes, truth.boxes)
    classes = truth.classes
    taken = np.zeros(len(classes), dtype=bool)
    pairs = []
    for i in np.argsort([-d.score for d in dets], kind="stable"):
        candidates = np.where((classes == dets[i].class_id) & ~taken & (ious[i] >= IOU_MATCH))[0]
        if len(candidates):
            j = candidates[np.argmax(ious[i, candidates])]
            taken[j] = True
            pairs.append((int(i), int(j)))
    return pairs


def macro_pr(confusion: np.ndarray) -> tuple[float, float]:
    """Macro precision and recall over the bins present in the truth (rows)."""
    support = confusion.sum(1)
    present = np.where(support > 0)[0]
    if not len(present):
        return math.nan, math.nan
    predicted = confusion.sum(0)
    diag = np.diag(confusion)
    precision = [diag[k] / predicted[k] if predicted[k] else 0.0 for k in present]
    recall = [diag[k] / support[k] for k in present]
    return float(np.mean(precision)), float(np.mean(recall))


def _wrapped_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.abs(np.arctan2(np.sin(a - b), np.cos(a - b))))


def _summary(errors: list[float]) -> dict:
    e = np.asarray([x for x in errors if math.isfinite(x)], float)
    if not len(e):
        return {"n": 0, "median": None, "p90": None}
    return {"n": int(len(e)), "median": round(float(np.median(e)), 4), "p90": round(float(np.percentile(e, 90)), 4)}


@dataclass
class MatchTally:
    """Counts and errors over many images; ``add`` one image at a time, ``report`` at the end."""

    detections: int = 0
    truths: int = 0
    matched: int = 0
    dist_confusion: np.ndarray = field(default_factory=lambda: np.zeros((N_BINS, N_BINS), dtype=int))
    rot_confusion: np.ndarray = field(default_factory=lambda: np.zeros((N_BINS, N_BINS), dtype=int))
    # The same bins read off the continuous heads (shared.bins of distance_m and yaw_rad), to compare.
    dist_from_metres: np.ndarray = field(default_factory=lambda: np.zeros((N_BINS, N_BINS), dtype=int))
    rot_from_yaw: np.ndarray = field(default_factory=lambda: np.zeros((N_BINS, N_BINS), dtype=int))
    dist_err: list = field(default_factory=list)
    dist_err_1m: list = field(default_factory=list)
    yaw_err: list = field(default_factory=list)
    bearing_err: list = field(default_factory=list)
    # Pairs whose true distance is beyond this are not tallied (None: all). Class P/R still count every box;
    # a ranged tally is for the bins and errors in the follower's working range.
    max_distance_m: float | None = None

    def add(self, truth: ImageTruth, dets: list, class_id: int | None = None) -> None:
        """One image; ``class_id`` restricts the tally to one class."""
        if class_id is not None:
            dets = [d for d in dets if d.class_id == class_id]
            keep = truth.classes == class_id
            truth = ImageTruth(truth.image_id, truth.path, truth.map, truth.width, truth.height, truth.rows[keep])
        self.detections += len(dets)
        self.truths += len(truth.rows)
        for i, j in match_image(truth, dets):
            self.matched += 1
            d, row = dets[i], truth.rows[j]
            if self.max_distance_m is not None and not row[C["distance_m"]] <= self.max_distance_m:
                continue
            true_dist_bin, true_rot_bin = int(row[C["distance_bin"]]), int(row[C["rotation_bin"]])
            if true_dist_bin >= 0:
                self.dist_confusion[true_dist_bin, d.distance_bin] += 1
                self.dist_from_metres[true_dist_bin, bins.distance_bin(d.distance_m)] += 1
            if true_rot_bin >= 0:
                self.rot_confusion[true_rot_bin, d.rotation_bin] += 1
                self.rot_from_yaw[true_rot_bin, bins.rotation_bin(d.yaw_rad)] += 1
            true_dist = row[C["distance_m"]]
            if math.isfinite(true_dist):
                err = abs(d.distance_m - true_dist)
                self.dist_err.append(err)
                if true_dist <= 1.0:
                    self.dist_err_1m.append(err)
            if math.isfinite(row[C["yaw_rad"]]):
                self.yaw_err.append(float(_wrapped_deg(np.float64(d.yaw_rad), row[C["yaw_rad"]])))
            if math.isfinite(row[C["bearing_rad"]]):
                self.bearing_err.append(float(_wrapped_deg(np.float64(d.bearing_rad), row[C["bearing_rad"]])))

    def report(self) -> dict:
        dp, dr = macro_pr(self.dist_confusion)
        rp, rr = macro_pr(self.rot_confusion)
        return {
            "detections": self.detections, "true_boxes": self.truths, "matched": self.matched,
            "class": {"precision": _ratio(self.matched, self.detections), "recall": _ratio(self.matched, self.truths)},
            "distance_bin": {"precision": _round(dp), "recall": _round(dr),
                             "confusion": self.dist_confusion.tolist()},
            "rotation_bin": {"precision": _round(rp), "recall": _round(rr), "confusion": self.rot_confusion.tolist()},
            "bins_from_continuous": {"distance": _pr(self.dist_from_metres), "rotation": _pr(self.rot_from_yaw)},
            "distance_error_m": {"within_1m": _summary(self.dist_err_1m), "all": _summary(self.dist_err)},
            "yaw_error_deg": _summary(self.yaw_err),
            "bearing_error_deg": _summary(self.bearing_err),
        }


def _pr(confusion: np.ndarray) -> dict:
    p, r = macro_pr(confusion)
    return {"precision": _round(p), "recall": _round(r)}


def _ratio(a: int, b: int):
    return round(a / b, 4) if b else None


def _round(x: float):
    return None if not math.isfinite(x) else round(x, 4)
