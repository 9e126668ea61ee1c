"""The dataset in YOLO form: `DIR/yolo/{split}/images/*.jpg`, `labels/*.txt`, `extra.jsonl`, `DIR/yolo/data.yaml`.

Why YOLO text labels: the model trained on this set is YOLOv5-style, and YOLOv5 (and the
ultralytics tools after it) read this layout as it is, one `class cx cy w h` line per box,
normalised to the image. What YOLO has no field for (distance and rotation, their bins,
visibility, marker) goes to `extra.jsonl`, one line per image with its boxes in the same
order as the image's text file, so a loader zips the two.

Images are hard links to the generator's files (relative symlinks where a hard link cannot
be made, a copy only as the last resort), so the export costs no space and is rebuilt from
scratch every time in seconds.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Callable, Iterable, Optional

import yaml

from dolo.dataset.plan import episode_dir, read_labels
from shared import bins

CLASSES = ("duckiebot", "duckie")  # YOLO class id = index
MIN_BOX_PX = 4  # a box narrower or lower than this is a few pixels of noise, not something to learn
EXTRA_FIELDS = ("distance_m", "bearing_rad", "yaw_rad", "rear_distance_m", "distance_bin", "rotation_bin",
                "visible_fraction", "truncated", "has_marker", "leader")


def clipped_box(obj: dict, width: int, height: int) -> Optional[list[float]]:
    """The object's box inside the image, or None when it has none or it is under MIN_BOX_PX a side."""
    box = obj.get("box")
    if box is None:
        return None
    x0, y0 = max(0.0, float(box[0])), max(0.0, float(box[1]))
    x1, y1 = min(float(width), float(box[2])), min(float(height), float(box[3]))
    if x1 - x0 < MIN_BOX_PX or y1 - y0 < MIN_BOX_PX:
        return None
    return [x0, y0, x1, y1]


def yolo_line(class_id: int, box: list[float], width: int, height: int) -> str:
    x0, y0, x1, y1 = box
    return (f"{class_id} {(x0 + x1) / 2 / width:.6f} {(y0 + y1) / 2 / height:.6f} "
            f"{(x1 - x0) / width:.6f} {(y1 - y0) / height:.6f}")


def read_yolo(path: Path, width: int, height: int) -> list[tuple[int, list[float]]]:
    """A YOLO text file back to (class id, [x0, y0, x1, y1] in pixels): the inverse of yolo_line."""
    boxes = []
    for line in Path(path).read_text().splitlines():
        if not line.strip():
            continue
        c, cx, cy, w, h = line.split()
        cx, cy, w, h = float(cx) * width, float(cy) * height, float(w) * width, float(h) * height
        boxes.append((int(c), [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]))
    return boxes


def _link(source: Path, target: Path) -> str:
    """Hard link, else relative symlink, else copy; returns which."""
    try:
        os.link(source, target)
        return "hardlink"
    except OSError:
        pass
    try:
        os.symlink(os.path.relpath(source, target.parent), target)
        return "symlink"
    except OSError:
        shutil.copy2(source, target)
        return "copy"


def _extra(obj: dict) -> dict:
    extra = {"class": obj["class"], **{k: obj.get(k) for k in EXTRA_FIELDS}}
    # The bins follow from the label's distance and yaw by shared/bins.py (its stored bins only where those
    # are unknown), so a set rendered before a change of the bins' definition exports with today's.
    extra["distance_bin"], extra["rotation_bin"] = bins.label_bins(obj)
    return extra


BoxSource = Callable[[Path, dict], list[tuple[dict, list[float]]]]


def ground_truth_boxes(image_path: Path, label: dict) -> list[tuple[dict, list[float]]]:
    """The label's own (object, box) pairs that are big enough to export."""
    pairs = []
    for obj in label["objects"]:
        box = clipped_box(obj, label["width"], label["height"])
        if box is not None:
            pairs.append((obj, box))
    return pairs


def export_yolo(out_dir: Path, plan: dict, splits: dict, boxes: BoxSource = ground_truth_boxes,
                label_source: str = "ground truth") -> dict:
    """Write DIR/yolo from the finished episodes; returns counts (boxes, skipped objects, how images were linked).

    ``boxes`` gives each image's (object, box) pairs: the ground truth by default, or the
    colour-mask labeller's (dolo.dataset.colour_masks) for the paper's labels."""
    out_dir = Path(out_dir)
    root = out_dir / "yolo"
    if root.exists():
        shutil.rmtree(root)  # links and small text files only; rebuilt whole so nothing stale survives
    counts: dict = {"label_source": label_source, "min_box_px": MIN_BOX_PX, "links": {}, "splits": {}}
    by_id = {e["id"]: e for e in plan["episodes"]}
    for split, episode_ids in splits.items():
        images_dir, labels_dir = root / split / "images", root / split / "labels"
        images_dir.mkdir(parents=True)
        labels_dir.mkdir(parents=True)
        split_counts = {"images": 0, "boxes": {c: 0 for c in CLASSES}, "skipped_objects": 0, "empty_images": 0}
        with open(root / split / "extra.jsonl", "w") as extra_file:
            for episode_id in episode_ids:
                if episode_id not in by_id:
                    raise KeyError(f"split {split} names episode {episode_id}, which the plan does not have")
                for label in read_labels(out_dir, episode_id):
                    source = episode_dir(out_dir, episode_id) / label["image"]
                    stem = f"{episode_id}_{label['frame']:06d}"
                    how = _link(source, images_dir / f"{stem}.jpg")
                    counts["links"][how] = counts["links"].get(how, 0) + 1
                    pairs = boxes(source, label)
                    lines = [yolo_line(CLASSES.index(obj["class"]), box, label["width"], label["height"])
                             for obj, box in pairs]
                    (labels_dir / f"{stem}.txt").write_text("".join(line + "\n" for line in lines))
                    extra_file.write(json.dumps({"image": f"images/{stem}.jpg",
                                                 "source": f"episodes/{episode_id}/{label['image']}",
                                                 "map": label["map"], "scene": label.get("scene"),
                                                 "boxes": [_extra(obj) for obj, _ in pairs]}) + "\n")
                    split_counts["images"] += 1
                    split_counts["empty_images"] += not pairs
                    split_counts["skipped_objects"] += len(label["objects"]) - len(pairs)
                    for obj, _ in pairs:
                        split_counts["boxes"][obj["class"]] += 1
        counts["splits"][split] = split_counts
    write_data_yaml(root, splits)
    return counts


def write_data_yaml(root: Path, split_names: Iterable[str]) -> Path:
    """data.yaml as YOLOv5 reads it (path, train/val/test, names), plus where our extra fields are."""
    names = list(split_names)
    doc = {
        # Absolute: YOLOv5 resolves a relative `path` against its own checkout, not this file.
        "path": str(root.resolve()),
        **{split: f"{split}/images" for split in ("train", "val", "test") if split in names},
        "names": dict(enumerate(CLASSES)),
        "nc": len(CLASSES),
        # Not read by YOLOv5; ours. test_map: the held-out map, for the cross-map test.
        "test_map": "test_map/images" if "test_map" in names else None,
        "extra": {split: f"{split}/extra.jsonl" for split in names},
        "distance_bins": {"edges_m": list(bins.DISTANCE_EDGES_M), "labels": list(bins.DISTANCE_LABELS)},
        "rotation_bins": {"edges_deg": list(bins.ROTATION_EDGES_DEG), "labels": list(bins.ROTATION_LABELS)},
    }
    path = root / "data.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path
