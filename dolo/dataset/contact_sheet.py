"""A contact sheet of labelled frames: a grid of tiles across maps and scene kinds, each with its boxes,
class, distance and rotation bins drawn on, so a person sees at a glance whether the labels fit the images."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from dolo.dataset.colour_masks import read_image
from dolo.dataset.export import clipped_box
from dolo.dataset.plan import episode_dir, read_labels
from shared import bins

TILE = (320, 240)  # half the sim's 640x480: 16 tiles make a 1280x960 sheet
COLOURS = {"duckiebot": (255, 0, 255), "duckie": (255, 255, 0)}  # BGR: magenta and cyan stand out on road and grass
FONT = cv2.FONT_HERSHEY_SIMPLEX


def pick(out_dir: Path, plan: dict, count: int = 16, episode_ids: Optional[list[str]] = None) -> list[tuple[str, dict]]:
    """Up to ``count`` (episode id, label) pairs, taken in turn from each (map, scene) group so that every map
    and scene kind shows; within a group the frames are spread over its length. Deterministic."""
    groups: dict[tuple[str, str], list[tuple[str, dict]]] = {}
    for episode in plan["episodes"]:
        if episode_ids is not None and episode["id"] not in episode_ids:
            continue
        for label in read_labels(out_dir, episode["id"]):
            groups.setdefault((label["map"], label.get("scene", "")), []).append((episode["id"], label))
    # Scene-major order: the first round shows every scene kind before any map repeats one.
    keys = sorted(groups, key=lambda k: (k[1], k[0]))
    chosen: list[tuple[str, dict]] = []
    round_ = 0
    while len(chosen) < count and any(round_ < len(g) for g in groups.values()):
        for key in keys:
            frames = groups[key]
            if round_ < len(frames) and len(chosen) < count:
                # Golden-ratio stepping spreads picks over the group rather than taking its first frames.
                chosen.append(frames[int(round_ * 0.618 * len(frames) + len(frames) // 2) % len(frames)])
        round_ += 1
    return chosen


def tile(image_bgr: np.ndarray, label: dict) -> np.ndarray:
    """One frame at TILE size with its ground-truth boxes and their bins drawn on."""
    sx, sy = TILE[0] / label["width"], TILE[1] / label["height"]
    out = cv2.resize(image_bgr, TILE, interpolation=cv2.INTER_AREA)
    for obj in label["objects"]:
        box = clipped_box(obj, label["width"], label["height"])
        if box is None:
            continue
        colour = COLOURS.get(obj["class"], (255, 255, 255))
        x0, y0, x1, y1 = int(box[0] * sx), int(box[1] * sy), int(box[2] * sx), int(box[3] * sy)
        cv2.rectangle(out, (x0, y0), (x1, y1), colour, 1 + bool(obj.get("leader")))
        dbin, rbin = obj.get("distance_bin", -1), obj.get("rotation_bin", -1)
        text = (f"{'bot' if obj['class'] == 'duckiebot' else 'duck'} "
                f"{bins.distance_label(dbin)}/{bins.rotation_label(rbin)}")
        if obj["class"] == "duckiebot" and not obj.get("has_marker"):
            text += " nomark"
        (tw, th), _ = cv2.getTextSize(text, FONT, 0.33, 1)
        ty = y0 - 3 if y0 > th + 4 else min(y1 + th + 3, TILE[1] - 16)
        tx = min(max(x0, 0), TILE[0] - tw - 1)
        cv2.rectangle(out, (tx - 1, ty - th - 2), (tx + tw + 1, ty + 2), (0, 0, 0), -1)  # readable on any ground
        cv2.putText(out, text, (tx, ty), FONT, 0.33, colour, 1, cv2.LINE_AA)
    caption = f"{label['map']} {label.get('scene', '')}{' DR' if label.get('domain_rand') else ''} #{label['frame']}"
    cv2.rectangle(out, (0, TILE[1] - 14), (TILE[0], TILE[1]), (0, 0, 0), -1)
    cv2.putText(out, caption, (3, TILE[1] - 4), FONT, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def write(out_dir: Path, plan: dict, path: Optional[Path] = None, count: int = 16, columns: int = 4) -> Path:
    """DIR/contact_sheet.png (or ``path``): ``count`` tiles, ``columns`` a row."""
    out_dir = Path(out_dir)
    path = Path(path) if path is not None else out_dir / "contact_sheet.png"
    picked = pick(out_dir, plan, count)
    if not picked:
        raise ValueError(f"no labelled frames in {out_dir} to draw")
    tiles = [tile(read_image(episode_dir(out_dir, eid) / label["image"]), label) for eid, label in picked]
    rows = -(-len(tiles) // columns)
    blank = np.zeros((TILE[1], TILE[0], 3), np.uint8)
    tiles += [blank] * (rows * columns - len(tiles))
    sheet = np.vstack([np.hstack(tiles[r * columns:(r + 1) * columns]) for r in range(rows)])
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), sheet):
        raise OSError(f"could not write {path}")
    return path
