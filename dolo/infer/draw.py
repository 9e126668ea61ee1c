"""Detections drawn on a frame: box, class and score, distance and rotation bins, metres and yaw."""

from __future__ import annotations

import math
from typing import Sequence

import cv2
import numpy as np

from dolo.infer.schema import Detection
from shared import bins

COLOURS = {"duckiebot": (255, 80, 40), "duckie": (40, 200, 255)}  # RGB


def draw_detections(image_rgb: np.ndarray, detections: Sequence[Detection]) -> np.ndarray:
    """A copy of the RGB image with each detection drawn on it."""
    out = image_rgb.copy()
    for d in detections:
        colour = COLOURS.get(d.class_name, (255, 255, 255))
        x0, y0, x1, y1 = (int(round(v)) for v in d.box)
        cv2.rectangle(out, (x0, y0), (x1, y1), colour, 2)
        lines = [f"{d.class_name} {d.score:.2f}",
                 f"{d.distance_m:.2f} m {bins.distance_label(d.distance_bin)}",
                 f"yaw {math.degrees(d.yaw_rad):+.0f} {bins.rotation_label(d.rotation_bin)}"]
        y = max(y0 - 4 - 13 * (len(lines) - 1), 11)
        for text in lines:
            (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
            cv2.rectangle(out, (x0, y - th - 2), (x0 + tw + 2, y + 2), colour, -1)
            cv2.putText(out, text, (x0 + 1, y), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
            y += 13
    return out


def montage(images: Sequence[np.ndarray], columns: int = 3, width: int = 426) -> np.ndarray:
    """RGB frames in a grid, each scaled to ``width`` px wide (a README picture of several detections)."""
    if not images:
        raise ValueError("no frames for a montage")
    tiles = [cv2.resize(im, (width, int(round(im.shape[0] * width / im.shape[1]))), interpolation=cv2.INTER_AREA)
             for im in images]
    h = max(t.shape[0] for t in tiles)
    tiles = [np.pad(t, ((0, h - t.shape[0]), (0, 0), (0, 0))) for t in tiles]
    tiles += [np.zeros_like(tiles[0])] * (-len(tiles) % columns)
    rows = [np.concatenate(tiles[i:i + columns], 1) for i in range(0, len(tiles), columns)]
    return np.concatenate(rows, 0)
