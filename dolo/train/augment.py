"""Label-keeping augmentation in numpy: a horizontal flip and a letterbox resize.

Labels here are one row per box, ``LABEL_COLUMNS``:
``[class, cx, cy, w, h, distance_bin, rotation_bin, distance_m, bearing_rad, yaw_rad]`` with the box
normalised to the image (as the dataset's YOLO text files have it) and the rest from ``extra.jsonl``.
A missing value is NaN (distance_m, bearing, yaw) or -1 (a bin: ``shared.bins.UNKNOWN``).
``dolo.train.loss.labels_to_targets`` turns rows of this into the loss's targets.
"""

from __future__ import annotations

import cv2
import numpy as np

from shared import bins

LABEL_COLUMNS = ("class", "cx", "cy", "w", "h", "distance_bin", "rotation_bin", "distance_m", "bearing_rad", "yaw_rad")
COL = {name: i for i, name in enumerate(LABEL_COLUMNS)}
LAST_ROTATION_BIN = len(bins.ROTATION_LABELS) - 1
PAD_VALUE = 114  # YOLOv5's grey: the padding is neither black road nor white line


def hflip(image: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mirror an image (H, W, C) left to right and its labels (N, 10) to match.

    What mirrors: the box centre (cx -> 1 - cx; w, h, cy unchanged), the bearing and the relative
    yaw (both measured positive to the left, so they change sign), and the rotation bin
    (k -> 4 - k: very left <-> very right, left <-> right, centre stays; unknown stays -1), which
    equals ``shared.bins.rotation_bin`` of the negated yaw because the bins' edges are symmetric.
    What does not: class, cy, the distance and its bin (a mirror keeps ranges). This is exact for
    the sim's camera, whose principal point is the image centre (cx = 319.5 on 640 px)."""
    flipped = np.ascontiguousarray(image[:, ::-1])
    out = np.array(labels, dtype=np.float64, copy=True).reshape(-1, len(LABEL_COLUMNS))
    out[:, COL["cx"]] = 1.0 - out[:, COL["cx"]]
    out[:, COL["bearing_rad"]] = -out[:, COL["bearing_rad"]]
    out[:, COL["yaw_rad"]] = -out[:, COL["yaw_rad"]]
    rot = out[:, COL["rotation_bin"]]
    known = rot >= 0
    rot[known] = LAST_ROTATION_BIN - rot[known]
    return flipped, out


def letterbox_geometry(src_hw: tuple[int, int], dst_hw: tuple[int, int]) -> tuple[float, int, int, int, int]:
    """(scale, resized h, resized w, top pad, left pad) that fit src into dst keeping the aspect ratio."""
    sh, sw = src_hw
    dh, dw = dst_hw
    scale = min(dh / sh, dw / sw)
    rh, rw = int(round(sh * scale)), int(round(sw * scale))
    # Padding split evenly (the extra pixel, if any, at the bottom/right) so the image stays centred.
    return scale, rh, rw, (dh - rh) // 2, (dw - rw) // 2


def letterbox(image: np.ndarray, labels: np.ndarray, dst_hw: tuple[int, int] = (256, 320)
              ) -> tuple[np.ndarray, np.ndarray]:
    """Resize an image (H, W, C) into ``dst_hw`` keeping its aspect ratio, padding with grey, and
    map labels normalised to the source image to labels normalised to the letterboxed image.

    640x480 -> 256x320 (h x w): scale 0.5 gives 320x240, padded with 8 rows at the top and bottom."""
    sh, sw = image.shape[:2]
    dh, dw = dst_hw
    scale, rh, rw, top, left = letterbox_geometry((sh, sw), dst_hw)
    # INTER_AREA when shrinking: averages pixels instead of skipping them, so small objects keep their edges.
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    resized = cv2.resize(image, (rw, rh), interpolation=interp) if (rh, rw) != (sh, sw) else image
    canvas = np.full((dh, dw) + image.shape[2:], PAD_VALUE, dtype=image.dtype)
    canvas[top:top + rh, left:left + rw] = resized
    out = np.array(labels, dtype=np.float64, copy=True).reshape(-1, len(LABEL_COLUMNS))
    # Normalised source -> source pixels -> resized pixels (actual rw/rh, not scale, to match the
    # rounded image) -> padded pixels -> normalised destination.
    out[:, COL["cx"]] = (out[:, COL["cx"]] * rw + left) / dw
    out[:, COL["cy"]] = (out[:, COL["cy"]] * rh + top) / dh
    out[:, COL["w"]] = out[:, COL["w"]] * rw / dw
    out[:, COL["h"]] = out[:, COL["h"]] * rh / dh
    return canvas, out


def unletterbox_xyxy(boxes: np.ndarray, src_hw: tuple[int, int], dst_hw: tuple[int, int]) -> np.ndarray:
    """Boxes (N, 4) x0 y0 x1 y1 in letterboxed pixels back to the source image's pixels (for decoding)."""
    sh, sw = src_hw
    _, rh, rw, top, left = letterbox_geometry(src_hw, dst_hw)
    out = np.array(boxes, dtype=np.float64, copy=True).reshape(-1, 4)
    out[:, [0, 2]] = (out[:, [0, 2]] - left) * sw / rw
    out[:, [1, 3]] = (out[:, [1, 3]] - top) * sh / rh
    return out
