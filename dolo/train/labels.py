"""The exported YOLO dataset (``dolo.dataset.export``) as label rows for training, and one sample's preparation.

A row is ``dolo.train.augment.LABEL_COLUMNS``: the YOLO text line's ``class cx cy w h`` (normalised)
zipped with the same box's entry in ``extra.jsonl`` (the export writes both in the same order).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from dolo.train import augment
from shared import bins


def _number(value) -> float:
    """A finite float, or NaN for None / non-finite (the rows are float arrays)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return math.nan
    return number if math.isfinite(number) else math.nan


def rows_from_yolo(text: str, extra_boxes: list[dict]) -> np.ndarray:
    """One image's YOLO text and its ``extra.jsonl`` boxes -> (N, 10) rows."""
    lines = [line.split() for line in text.splitlines() if line.strip()]
    if len(lines) != len(extra_boxes):
        raise ValueError(f"{len(lines)} YOLO boxes but {len(extra_boxes)} extra entries: the export is out of step")
    rows = []
    for parts, extra in zip(lines, extra_boxes):
        dist_bin, rot_bin = extra.get("distance_bin"), extra.get("rotation_bin")
        rows.append([float(parts[0]), *(float(v) for v in parts[1:5]),
                     bins.UNKNOWN if dist_bin is None else int(dist_bin),
                     bins.UNKNOWN if rot_bin is None else int(rot_bin),
                     *(_number(extra.get(k)) for k in ("distance_m", "bearing_rad", "yaw_rad"))])
    return np.array(rows, dtype=np.float64).reshape(-1, len(augment.LABEL_COLUMNS))


def read_split(split_dir: Path) -> list[tuple[Path, np.ndarray]]:
    """``DIR/yolo/{split}`` -> [(image path, rows)] in ``extra.jsonl``'s order."""
    split_dir = Path(split_dir)
    out = []
    for line in (split_dir / "extra.jsonl").read_text().splitlines():
        if not line.strip():
            continue
        entry = json.loads(line)
        image = split_dir / entry["image"]
        text = (split_dir / "labels" / (Path(entry["image"]).stem + ".txt")).read_text()
        out.append((image, rows_from_yolo(text, entry["boxes"])))
    return out


def prepare(image_path: Path, rows: np.ndarray, input_hw: tuple[int, int], flip: bool = False,
            image: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray]:
    """Read (RGB), optionally mirror, letterbox to ``input_hw``: -> (uint8 H x W x 3, rows normalised to the input).

    The flip comes first, on the source image, so that it mirrors about the camera's own centre line."""
    if image is None:
        bgr = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(f"cannot read image {image_path}")
        image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if flip:
        image, rows = augment.hflip(image, rows)
    return augment.letterbox(image, rows, input_hw)
