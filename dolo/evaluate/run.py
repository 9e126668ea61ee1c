"""Score an exported model on dataset splits: OUT/eval.json, OUT/report.md and the pictures.

Each split gets: mAP (``dolo.evaluate.coco``), Table III's P/R and the continuous errors
(``dolo.evaluate.matching``), the same per class and per map, a PR-curve plot and the bins'
confusion matrices. The model runs through ``dolo.infer.detector`` exactly as `dolo detect` runs it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Sequence

from tqdm import tqdm

from dolo.evaluate import coco, plots
from dolo.evaluate.groundtruth import read_truth
from dolo.evaluate.matching import IOU_MATCH, MatchTally, match_image
from dolo.infer.detector import CONF_THRESHOLD, EVAL_CONF_THRESHOLD, Detector, read_rgb

DEFAULT_SPLITS = ("test", "test_map")
WORKING_RANGE_M = 1.0  # the follower's working range: the bins and errors are also given for objects this near


def markerless_recall(truths, operating: dict) -> dict:
    """Recall of duckiebots without the ArUco marker (the ones only DOLO can see); ``operating``: image id ->
    its detections at the operating point."""
    found = total = 0
    for t in truths:
        if t.has_marker is None:
            continue
        subset = (t.classes == 0) & ~t.has_marker
        total += int(subset.sum())
        found += sum(1 for _, j in match_image(t, operating[t.image_id]) if subset[j])
    return {"true_boxes": total, "recall": round(found / total, 4) if total else None}


def _split_rows(truths, low: dict, names: Sequence[str]) -> dict:
    """mAP and the matched metrics for a set of images (all of a split, or one map's)."""
    ids = [t.image_id for t in truths]
    row = coco.coco_map(truths, low, names, ids)
    tally = MatchTally()
    near = MatchTally(max_distance_m=WORKING_RANGE_M)
    per_class = {name: MatchTally() for name in names}
    operating = {t.image_id: [d for d in low[t.image_id] if d.score >= CONF_THRESHOLD] for t in truths}
    for t in truths:
        tally.add(t, operating[t.image_id])
        near.add(t, operating[t.image_id])
        for c, name in enumerate(names):
            per_class[name].add(t, operating[t.image_id], class_id=c)
    out = {"images": len(truths), "map50": row["map50"], "map50_95": row["map50_95"], **tally.report()}
    out["per_class"] = {name: {**row["per_class"][name], **per_class[name].report()} for name in names}
    out["markerless_duckiebots"] = markerless_recall(truths, operating)
    near_report = near.report()
    out["within_1m"] = {k: near_report[k] for k in ("distance_bin", "rotation_bin", "bins_from_continuous",
                                                     "yaw_error_deg", "bearing_error_deg")}
    return out, row["pr_curves"]


def evaluate_model(model: Path, data: Path, out_dir: Path, splits: Sequence[str] = DEFAULT_SPLITS,
                   threads: int = 1, progress: bool = True) -> dict:
    detector = Detector(Path(model), threads=threads)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    doc = {"model": str(model), "data": str(data), "conf_threshold": CONF_THRESHOLD,
           "map_conf_threshold": EVAL_CONF_THRESHOLD, "iou_match": IOU_MATCH,
           "training": detector.meta.get("training", {}), "ordinal": detector.meta["ordinal"], "splits": {}}
    for split in splits:
        truths = read_truth(Path(data), split)
        low, seconds = {}, 0.0
        for t in tqdm(truths, desc=f"eval {split}", unit="img", disable=not progress):
            image = read_rgb(t.path)
            t.height, t.width = image.shape[:2]
            low[t.image_id] = detector.detect(image, conf_threshold=EVAL_CONF_THRESHOLD)
            seconds += detector.last_timings.total_ms / 1e3
        result, curves = _split_rows(truths, low, detector.names)
        maps = sorted({t.map for t in truths})
        result["per_map"] = {m: _split_rows([t for t in truths if t.map == m], low, detector.names)[0]
                             for m in maps} if len(maps) > 1 else {}
        for row in result["per_map"].values():
            row.pop("per_class", None)
        result["mean_detect_ms"] = round(1e3 * seconds / max(1, len(truths)), 2)
        result["pr_plot"] = plots.pr_curves(curves, result["per_class"], f"{split}: precision-recall at IoU 0.5",
                                            out_dir / f"pr_{split}.png").name
        result["confusion_plot"] = plots.confusion_matrices(
            result["distance_bin"]["confusion"], result["rotation_bin"]["confusion"],
            f"{split}: bins of matched detections", out_dir / f"confusion_{split}.png").name
        doc["splits"][split] = result
    doc["evaluated_at"] = time.strftime("%Y-%m-%d %H:%M:%S")
    (out_dir / "eval.json").write_text(json.dumps(doc, indent=1) + "\n")
    (out_dir / "report.md").write_text(report_markdown(doc))
    return doc


def _f(x, digits: int = 3) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def metric_cells(row: dict) -> list[str]:
    """The Table III cells of one evaluated row, then our continuous errors."""
    d1 = row["distance_error_m"]["within_1m"]["median"]
    yaw = row["yaw_error_deg"]["median"]
    return [_f(row["map50"]), _f(row["map50_95"]), _f(row["class"]["precision"]), _f(row["class"]["recall"]),
            _f(row["distance_bin"]["precision"]), _f(row["distance_bin"]["recall"]),
            _f(row["rotation_bin"]["precision"]), _f(row["rotation_bin"]["recall"]),
            "–" if d1 is None else f"{100 * d1:.1f}", "–" if yaw is None else f"{yaw:.1f}"]


TABLE_HEADER = ["mAP@0.5", "mAP@0.5:0.95", "class P", "class R", "dist P", "dist R", "rot P", "rot R",
                "dist err ≤1 m (cm, median)", "yaw err (°, median)"]


def _table(first: str, rows: list[tuple[str, list[str]]]) -> str:
    lines = ["| " + " | ".join([first, *TABLE_HEADER]) + " |", "|" + "---|" * (len(TABLE_HEADER) + 1)]
    lines += ["| " + " | ".join([name, *cells]) + " |" for name, cells in rows]
    return "\n".join(lines)


def report_markdown(doc: dict) -> str:
    parts = [f"# DOLO evaluation: {doc['model']}", "",
             f"Data {doc['data']}; operating threshold {doc['conf_threshold']} (P/R, bins, errors), "
             f"mAP from detections at ≥ {doc['map_conf_threshold']}; matches at IoU ≥ {doc['iou_match']}. "
             f"Ordinal head: {doc['ordinal']}.", ""]
    for split, row in doc["splits"].items():
        parts += [f"## {split}: {row['images']} images, {row['true_boxes']} boxes", "",
                  _table("rows", [("all", metric_cells(row))]
                         + [(name, metric_cells(r)) for name, r in row["per_class"].items()]
                         + [(m, metric_cells(r)) for m, r in row["per_map"].items()]), "",
                  f"Within {WORKING_RANGE_M:g} m: distance bin P/R {_f(row['within_1m']['distance_bin']['precision'])}/"
                  f"{_f(row['within_1m']['distance_bin']['recall'])}, rotation bin P/R "
                  f"{_f(row['within_1m']['rotation_bin']['precision'])}/{_f(row['within_1m']['rotation_bin']['recall'])}"
                  f", yaw error median {_f(row['within_1m']['yaw_error_deg']['median'], 1)}°. "
                  f"Bins read off the continuous heads: distance P/R "
                  f"{_f(row['bins_from_continuous']['distance']['precision'])}/"
                  f"{_f(row['bins_from_continuous']['distance']['recall'])}, rotation P/R "
                  f"{_f(row['bins_from_continuous']['rotation']['precision'])}/"
                  f"{_f(row['bins_from_continuous']['rotation']['recall'])}. "
                  f"Markerless duckiebots: recall {_f(row['markerless_duckiebots']['recall'])} of "
                  f"{row['markerless_duckiebots']['true_boxes']}. "
                  f"Bearing error median {_f(row['bearing_error_deg']['median'], 2)}°; distance error median "
                  f"(all ranges) {_f(row['distance_error_m']['all']['median'], 3)} m; mean detect "
                  f"{row['mean_detect_ms']} ms/image.", "",
                  f"![PR curves]({row['pr_plot']}) ![bin confusion]({row['confusion_plot']})", ""]
    return "\n".join(parts)
