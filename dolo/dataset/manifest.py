"""`DIR/manifest.json` and `DIR/README.md`: what the dataset holds, counted from its labels, and how it was made.

Counts are per map, split, class, distance bin and rotation bin (the paper's Table I and
more), over the boxes a detector is trained on (those the export keeps: see
dolo.dataset.export.MIN_BOX_PX); objects without a box (hidden, or under the minimum size)
are counted apart. A sha256 of every labels file, and of all of them in plan order, lets a
reader check that a copy, or a regeneration from the same seed, is the same set.
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from pathlib import Path
from typing import Optional

from dolo.dataset.export import CLASSES, MIN_BOX_PX, clipped_box
from dolo.dataset.plan import labels_path, plan_maps, read_labels
from dolo.dataset.splits import SPLITS, split_of
from shared import bins

BIN_COLUMNS = 5  # bins 0..4; -1 (unknown) gets its own column when it occurs


def _share(part: int, whole: int) -> Optional[float]:
    return round(part / whole, 4) if whole else None


def label_hashes(out_dir: Path, plan: dict) -> tuple[dict[str, str], str]:
    """sha256 of each episode's labels.jsonl, and of their concatenation in plan order."""
    total = hashlib.sha256()
    each = {}
    for episode in plan["episodes"]:
        data = labels_path(out_dir, episode["id"]).read_bytes()
        each[episode["id"]] = hashlib.sha256(data).hexdigest()
        total.update(data)
    return each, total.hexdigest()


def _new_group() -> dict:
    return {"episodes": 0, "images": 0, "empty_images": 0, "domain_rand_images": 0,
            "boxes": Counter(), "instances": Counter(), "truncated": 0, "markerless_duckiebots": 0}


def count(out_dir: Path, plan: dict, splits: dict) -> dict:
    """Every count the manifest shows, from the labels on disk."""
    owner = split_of(splits)
    by_map = {m: _new_group() for m in plan_maps(plan)}
    by_split = {s: _new_group() for s in SPLITS}
    total = _new_group()
    per_class = {c: {"distance_bins": Counter(), "rotation_bins": Counter(), "truncated": 0, "instances": 0,
                     "boxes": 0, "no_box": 0} for c in CLASSES}
    scenes: Counter = Counter()
    for episode in plan["episodes"]:
        groups = (by_map[episode["map"]], by_split[owner[episode["id"]]], total)
        for group in groups:
            group["episodes"] += 1
        for label in read_labels(out_dir, episode["id"]):
            scenes[label.get("scene", "unknown")] += 1
            kept = [o for o in label["objects"] if clipped_box(o, label["width"], label["height"]) is not None]
            for group in groups:
                group["images"] += 1
                group["empty_images"] += not kept
                group["domain_rand_images"] += bool(label.get("domain_rand"))
                group["instances"].update(o["class"] for o in label["objects"])
                group["boxes"].update(o["class"] for o in kept)
                group["truncated"] += sum(bool(o.get("truncated")) for o in kept)
                group["markerless_duckiebots"] += sum(o["class"] == "duckiebot" and not o.get("has_marker")
                                                      for o in kept)
            for obj in label["objects"]:
                per_class[obj["class"]]["instances"] += 1
            for obj in kept:
                entry = per_class[obj["class"]]
                entry["boxes"] += 1
                entry["truncated"] += bool(obj.get("truncated"))
                dbin, rbin = bins.label_bins(obj)
                entry["distance_bins"][int(dbin)] += 1
                entry["rotation_bins"][int(rbin)] += 1
    for entry in per_class.values():
        entry["no_box"] = entry["instances"] - entry["boxes"]
        entry["distance_bins"] = {str(k): v for k, v in sorted(entry["distance_bins"].items())}
        entry["rotation_bins"] = {str(k): v for k, v in sorted(entry["rotation_bins"].items())}

    def finish(group: dict) -> dict:
        boxes = sum(group["boxes"].values())
        duckiebots = group["boxes"]["duckiebot"]
        return {**group, "boxes": {c: group["boxes"][c] for c in CLASSES},
                "instances": {c: group["instances"][c] for c in CLASSES},
                "empty_share": _share(group["empty_images"], group["images"]),
                "domain_rand_share": _share(group["domain_rand_images"], group["images"]),
                "truncated_share": _share(group["truncated"], boxes),
                "markerless_share": _share(group["markerless_duckiebots"], duckiebots)}

    return {"total": finish(total), "per_map": {m: finish(g) for m, g in by_map.items()},
            "per_split": {s: finish(g) for s, g in by_split.items()}, "per_class": per_class,
            "scenes": dict(sorted(scenes.items()))}


def build(out_dir: Path, plan: dict, splits: dict, *, command: str, hold_out_map: Optional[str],
          export: Optional[dict] = None, colour_masks: Optional[dict] = None, seconds: Optional[float] = None) -> dict:
    each, all_hash = label_hashes(out_dir, plan)
    return {
        "dataset": "DOLO",
        "command": command,
        "generation_seconds": seconds,
        "hold_out_map": hold_out_map,
        "counts": count(out_dir, plan, splits),
        "bins": {"distance_edges_m": list(bins.DISTANCE_EDGES_M), "distance_labels": list(bins.DISTANCE_LABELS),
                 "rotation_edges_deg": list(bins.ROTATION_EDGES_DEG), "rotation_labels": list(bins.ROTATION_LABELS)},
        "boxes_rule": f"objects with no box (nothing visible) or a box under {MIN_BOX_PX} px a side are counted "
                      "as instances but not exported or counted as boxes",
        "export": export,
        "colour_masks": colour_masks,
        "labels_sha256": each,
        "labels_sha256_all": all_hash,
        "splits": splits,
        "plan": plan,
    }


def _table(header: list[str], rows: list[list]) -> str:
    def cell(v):
        if v is None:
            return "–"
        if isinstance(v, float):
            return f"{100 * v:.0f} %"
        return str(v)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def _group_rows(groups: dict) -> list[list]:
    return [[name, g["episodes"], g["images"], g["empty_images"], g["boxes"]["duckiebot"], g["boxes"]["duckie"],
             g["markerless_share"], g["truncated_share"], g["domain_rand_share"]]
            for name, g in groups.items() if g["episodes"]]


GROUP_HEADER = ["episodes", "images", "empty", "duckiebot boxes", "duckie boxes", "markerless", "truncated",
                "domain rand"]


def markdown(manifest: dict, sheet: Optional[str] = "contact_sheet.png") -> str:
    """The README: ``sheet`` is the contact sheet's path relative to it (None: no picture)."""
    counts = manifest["counts"]
    total = counts["total"]
    out = ["# DOLO dataset", "",
           f"Made by `{manifest['command']}`"
           + (f" in {manifest['generation_seconds'] / 60:.1f} min" if manifest.get("generation_seconds") else "")
           + f". {total['images']} images, {sum(total['boxes'].values())} boxes, "
           f"{total['empty_images']} empty frames. Labels sha256 (all, plan order): `{manifest['labels_sha256_all']}`.",
           "", *([f"![Labelled frames: boxes, class, distance and rotation bins]({sheet})", ""] if sheet else []),
           "## Per map (Table I)", "",
           _table(["map", *GROUP_HEADER], _group_rows(counts["per_map"])
                  + [["**all**", *[r for r in _group_rows({"all": total})[0][1:]]]]),
           "", f"Held out of training: **{manifest['hold_out_map'] or 'none'}** (all its episodes in `test_map`).",
           "", "## Per split (by episode; no episode in two splits)", "",
           _table(["split", *GROUP_HEADER], _group_rows(counts["per_split"])), ""]
    dist_labels, rot_labels = manifest["bins"]["distance_labels"], manifest["bins"]["rotation_labels"]
    for key, labels, title in (("distance_bins", dist_labels, "Distance bins (camera to object centre, ground plane)"),
                               ("rotation_bins", rot_labels, "Rotation bins (relative yaw, + left)")):
        used = sorted({int(k) for c in counts["per_class"].values() for k in c[key]} | set(range(BIN_COLUMNS)))
        header = ["class", *[labels[b] if 0 <= b < len(labels) else "unknown" for b in used]]
        rows = [[c, *[counts["per_class"][c][key].get(str(b), 0) for b in used]] for c in CLASSES]
        out += [f"## {title}", "", _table(header, rows), ""]
    out += ["## Scenes", "", _table(["scene", "images"], [[k, v] for k, v in counts["scenes"].items()]), "",
            f"Boxes: {manifest['boxes_rule']}: "
            + ", ".join(f"{c} {e['no_box']} of {e['instances']} instances without a box"
                        for c, e in counts["per_class"].items()) + ".", ""]
    colour = manifest.get("colour_masks")
    if colour:
        out += ["## The paper's colour-mask labels against ground truth", "",
                f"{colour['images']} images. HSV threshold, open and close, largest contour per class "
                "(`dolo/dataset/colour_masks.py`). IoU of each ground-truth box with its class's colour box "
                "(0 when there is none); single: frames with one object of the class, the paper's setting; "
                "false boxes: frames without the class where the mask still gives a box.", "",
                _table(["class", "boxes", "mean IoU", "IoU ≥ 0.5", "single: boxes", "single: mean IoU",
                        "single: IoU ≥ 0.5", "false boxes"],
                       [[c, e["boxes"], _num(e["mean_iou"]), e["share_iou_ge_0_5"], e["single_object_boxes"],
                         _num(e["single_object_mean_iou"]), e["single_object_share_iou_ge_0_5"],
                         e["false_box_share"]] for c, e in colour["classes"].items()]), ""]
    export = manifest.get("export")
    if export:
        out += ["## Files", "",
                "`yolo/{split}/images/*.jpg` (links to `episodes/`), `yolo/{split}/labels/*.txt` "
                "(`class cx cy w h`, normalised; 0 duckiebot, 1 duckie), `yolo/{split}/extra.jsonl` (one line per "
                "image: distance, bearing, yaw, rear distance, bins, visibility, marker, per box in the text file's "
                f"order), `yolo/data.yaml`. Boxes from: {export['label_source']}. YOLO text labels because the "
                "model is YOLOv5-style and its loaders read this layout as it is.", ""]
    return "\n".join(out) + "\n"


def _num(v: Optional[float]) -> Optional[str]:
    return None if v is None else f"{v:.2f}"


def write_docs(manifest: dict, path: Path, sheet_name: str) -> Path:
    """The README as a page of the project's docs (beside the copied contact sheet ``sheet_name``)."""
    path.write_text(markdown(manifest, sheet_name))
    return path


def write(out_dir: Path, manifest: dict) -> tuple[Path, Path]:
    out_dir = Path(out_dir)
    json_path, md_path = out_dir / "manifest.json", out_dir / "README.md"
    json_path.write_text(json.dumps(manifest, indent=1) + "\n")
    md_path.write_text(markdown(manifest))
    return json_path, md_path
