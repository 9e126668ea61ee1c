"""The paper's labelling, reimplemented: a box per class from a colour mask, and how well it agrees
with the ground-truth boxes.

The paper thresholded yellow for duckies and red for its duckiebots (HSV), cleaned the mask
with a morphological open and close, and boxed the largest contour: one box per class per
image. Our sim draws its duckiebots in several body colours (measured on generated frames:
red, hue 0..10 of 180, about a third; a saturated dark blue, hue 110..130, value 70..100,
about a third, the leader among them; green, hue 40..60, the rest), each with a yellow
duckie riding on top. A faithful port keeps the paper's red range and adds the blue, so
that it is the method (threshold, largest contour) being measured and not a colour the
paper never saw; green is left out, as grass has the same hue and a paper-style rule
could not take one without the other. The sky (hue about 100, paler) stays out of the blue.
The yellow range takes the duckies' yellow (hue about 25) and, as in the paper, also the
lane's yellow dashes and a robot's roof duckie; the red one, as in the paper, also stop
lines and signs: that is the cost we measure.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Optional

import cv2
import numpy as np

from dolo.dataset.export import CLASSES, clipped_box

# OpenCV HSV: hue 0..179, saturation and value 0..255. (low, high) pairs; several ranges are OR-ed.
HSV_RANGES = {
    "duckie": [((18, 120, 80), (35, 255, 255))],
    # The paper's red (hue wraps at 180, so two ranges), and the sim's blue body.
    "duckiebot": [((0, 120, 60), (10, 255, 255)), ((170, 120, 60), (179, 255, 255)),
                  ((108, 150, 35), (132, 255, 255))],
}
# Open small (a far robot is a few pixels tall and a 5x5 open erases it), close wider (a robot's body is cut into
# pieces by its wheels, marker and roof duckie). Chosen on generated frames: 5/5 gave a duckiebot mean IoU of 0.11,
# 3/9 0.16, 3/15 0.18 but merges neighbours; duckies barely change.
OPEN_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
CLOSE_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))
MIN_CONTOUR_AREA_PX = 10  # a smaller blob after the open is noise, not an object
IOU_GOOD = 0.5


def mask(image_bgr: np.ndarray, class_name: str) -> np.ndarray:
    """The cleaned binary mask of one class's colour: threshold, open (drops specks), close (fills gaps)."""
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    combined = np.zeros(hsv.shape[:2], np.uint8)
    for low, high in HSV_RANGES[class_name]:
        combined |= cv2.inRange(hsv, np.array(low, np.uint8), np.array(high, np.uint8))
    opened = cv2.morphologyEx(combined, cv2.MORPH_OPEN, OPEN_KERNEL)
    return cv2.morphologyEx(opened, cv2.MORPH_CLOSE, CLOSE_KERNEL)


def colour_boxes(image_bgr: np.ndarray) -> dict[str, Optional[list[float]]]:
    """Class -> [x0, y0, x1, y1] of its largest colour contour, or None: at most one box per class, as the paper."""
    boxes: dict[str, Optional[list[float]]] = {}
    for class_name in CLASSES:
        contours, _ = cv2.findContours(mask(image_bgr, class_name), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        largest = max(contours, key=cv2.contourArea, default=None)
        if largest is None or cv2.contourArea(largest) < MIN_CONTOUR_AREA_PX:
            boxes[class_name] = None
            continue
        x, y, w, h = cv2.boundingRect(largest)
        boxes[class_name] = [float(x), float(y), float(x + w), float(y + h)]
    return boxes


def iou(a: Optional[list[float]], b: Optional[list[float]]) -> float:
    if a is None or b is None:
        return 0.0
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    if w <= 0 or h <= 0:
        return 0.0
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def read_image(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"cannot read image {path}")
    return image


def colour_mask_pairs(image_path: Path, label: dict) -> list[tuple[dict, list[float]]]:
    """The export's box source for the paper's labels: the colour boxes, each with the ground-truth object of its
    class it overlaps most (for the distance and rotation the paper took from the sim's state), or a bare one."""
    pairs = []
    for class_name, box in colour_boxes(read_image(image_path)).items():
        if box is None or clipped_box({"box": box}, label["width"], label["height"]) is None:
            continue
        same = [o for o in label["objects"] if o["class"] == class_name and o.get("box") is not None]
        best = max(same, key=lambda o: iou(o["box"], box), default=None)
        if best is None or iou(best["box"], box) == 0.0:
            best = {"class": class_name}
        pairs.append((best, box))
    return pairs


def agreement(labelled_images: Iterable[tuple[Path, dict]]) -> dict:
    """How the colour-mask boxes agree with the ground truth, per class.

    Over every exportable ground-truth box: the IoU with its class's colour box (0 when there is
    none; one colour box per class, so the second duckie of a frame scores against the first's box),
    its mean and the share at IoU >= 0.5; the same on frames with exactly one object of the class
    (the paper's setting); and the share of frames without the class where the mask still boxes
    something (false boxes: lane dashes, a robot's roof duckie, red and yellow hard negatives)."""
    per: dict[str, dict] = {c: {"ious": [], "single_ious": [], "absent": 0, "false_boxes": 0} for c in CLASSES}
    images = 0
    for image_path, label in labelled_images:
        images += 1
        found = colour_boxes(read_image(image_path))
        for class_name in CLASSES:
            truth = [b for o in label["objects"] if o["class"] == class_name
                     for b in [clipped_box(o, label["width"], label["height"])] if b is not None]
            entry = per[class_name]
            if not truth:
                entry["absent"] += 1
                entry["false_boxes"] += found[class_name] is not None
                continue
            scores = [iou(box, found[class_name]) for box in truth]
            entry["ious"] += scores
            if len(truth) == 1:
                entry["single_ious"] += scores
    result: dict = {"images": images, "iou_good": IOU_GOOD, "hsv_ranges": HSV_RANGES,
                    "open_close_px": [OPEN_KERNEL.shape[0], CLOSE_KERNEL.shape[0]], "classes": {}}
    for class_name, entry in per.items():
        ious, single = np.array(entry["ious"]), np.array(entry["single_ious"])
        result["classes"][class_name] = {
            "boxes": int(ious.size),
            "mean_iou": round(float(ious.mean()), 3) if ious.size else None,
            "share_iou_ge_0_5": round(float((ious >= IOU_GOOD).mean()), 3) if ious.size else None,
            "single_object_boxes": int(single.size),
            "single_object_mean_iou": round(float(single.mean()), 3) if single.size else None,
            "single_object_share_iou_ge_0_5": round(float((single >= IOU_GOOD).mean()), 3) if single.size else None,
            "frames_without_class": entry["absent"],
            "false_box_share": round(entry["false_boxes"] / entry["absent"], 3) if entry["absent"] else None,
        }
    return result
