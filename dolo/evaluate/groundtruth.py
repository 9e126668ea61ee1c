"""One exported split's ground truth in the source images' pixels, with each box's attributes.

Read from ``DIR/yolo/<split>`` (``extra.jsonl`` and the YOLO text files, via ``dolo.train.labels``):
boxes x0, y0, x1, y1 in pixels of the source image (the sim's 640x480), class, distance and rotation
bins (-1 unknown), distance (m), bearing and relative yaw (rad, NaN unknown), and the image's map.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dolo.train import augment
from dolo.train import labels as labels_mod
from dolo.train.data import split_dir

C = augment.COL


@dataclass
class ImageTruth:
    image_id: int
    path: Path
    map: str
    width: int
    height: int
    rows: np.ndarray  # (N, 10) augment.LABEL_COLUMNS, boxes normalised to the source image
    has_marker: np.ndarray | None = None  # (N,) bool: a duckiebot carrying the leader's ArUco marker

    @property
    def boxes(self) -> np.ndarray:
        """(N, 4) x0, y0, x1, y1 in source pixels."""
        r = self.rows
        cx, cy, w, h = r[:, C["cx"]] * self.width, r[:, C["cy"]] * self.height, r[:, C["w"]] * self.width, \
            r[:, C["h"]] * self.height
        return np.column_stack((cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2))

    @property
    def classes(self) -> np.ndarray:
        return self.rows[:, C["class"]].astype(int)


def read_truth(dataset_dir: Path, split: str, image_size: tuple[int, int] = (640, 480)) -> list[ImageTruth]:
    """Every image of ``split``; ``image_size`` (w, h) is the source size (the export keeps the sim's)."""
    folder = split_dir(Path(dataset_dir), split)
    if not (folder / "extra.jsonl").is_file():
        raise FileNotFoundError(f"no split {split!r} at {folder} (export the dataset first: duckiefollow dolo dataset)")
    entries = [json.loads(line) for line in (folder / "extra.jsonl").read_text().splitlines() if line.strip()]
    items = labels_mod.read_split(folder)
    w, h = image_size
    return [ImageTruth(i, path, entry.get("map", "?"), w, h, rows,
                       np.array([bool(b.get("has_marker")) for b in entry["boxes"]], dtype=bool))
            for i, ((path, rows), entry) in enumerate(zip(items, entries))]
