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


def _interest(label: dict) -> float:
    """The tallest kept box's height: a tile shows best what is big enough to read."""
    heights = [box[3] - box[1] for o in label["objects"]
               for box in [clipped_box(o, label["width"], label["height"])] if box is not None]
    return max(heights, default=0.0)


def pick(out_dir: Path, plan: dict, count: int = 16, episode_ids: Optional[list[str]] = None) -> list[tuple[str, dict]]:
    """Up to ``count`` (episode id, label) pairs: the scene kinds in turn, each time on the next map of that kind, and
    within a (scene, map) group frames from the tallest-box quarter down. Deterministic."""
    groups: dict[str, dict[str, list[tuple[str, dict]]]] = {}
    for episode in plan["episodes"]:
        if episode_ids is not None and episode["id"] not in episode_ids:
            continue
        for label in read_labels(out_dir, episode["id"]):
            groups.setdefault(label.get("scene", ""), {}).setdefault(label["map"], []).append((episode["id"], label))
    for by_map in groups.values():
        for frames in by_map.values():
            frames.sort(key=lambda pair: (-_interest(pair[1]), pair[0], pair[1]["frame"]))
    scenes = sorted(groups)
    chosen: list[tuple[str, dict]] = []
    used: dict[tuple[str, str], int] = {}
    turn = 0
    while len(chosen) < count and sum(len(f) for m in groups.values() for f in m.values()) > len(chosen):
        scene = scenes[turn % len(scenes)]
        maps = sorted(groups[scene])
        # Offset by the scene's index so that the first round already spreads the scenes over different maps.
        for step in range(len(maps)):
            map_name = maps[(turn // len(scenes) + scenes.index(scene) + step) % len(maps)]
            frames = groups[scene][map_name]
            taken = used.get((scene, map_name), 0)
            if taken < len(frames):
                # From the tallest quarter down: readable boxes, not only the ones that fill the frame.
                index = int(len(frames) * ((0.25 + 0.35 * taken) % 1.0))
                while frames[index] in chosen:
                    index = (index + 1) % len(frames)
                chosen.append(frames[index])
                used[(scene, map_name)] = taken + 1
                break
        turn += 1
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
