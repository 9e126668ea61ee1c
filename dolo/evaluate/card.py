"""models/dolo.json: what a shipped model is, how it was made and how well it does, in one file.

Built from the model's own metadata (training commands, dataset, hash, time) and the eval.json files
of `dolo eval` (one per evaluated set), plus the latency benchmark's JSON if given.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Optional, Sequence

from dolo.infer.detector import Detector

HEADLINE = ("map50", "map50_95", "class", "distance_bin", "rotation_bin", "distance_error_m", "yaw_error_deg",
            "bearing_error_deg", "markerless_duckiebots", "within_1m", "images", "true_boxes")


def _headline(row: dict) -> dict:
    out = {k: row[k] for k in HEADLINE if k in row}
    def drop_confusion(d: dict) -> dict:
        return {k: ({kk: vv for kk, vv in v.items() if kk != "confusion"} if k.endswith("_bin") else v)
                for k, v in d.items()}

    out = drop_confusion(out)
    if "within_1m" in out:
        out["within_1m"] = drop_confusion(out["within_1m"])
    return out


def build_card(model: Path, evals: Sequence[tuple[str, Path]], latency: Optional[Path] = None) -> dict:
    det = Detector(Path(model))
    meta = det.meta
    card = {"model": str(model), "sha256": hashlib.sha256(Path(model).read_bytes()).hexdigest(),
            "size_mb": round(Path(model).stat().st_size / 1e6, 2), "format": meta["format"],
            "input_hw": meta["input_hw"], "ordinal": meta["ordinal"], "names": meta["names"],
            "training": meta.get("training", {}), "metrics": {}}
    for name, path in evals:
        path = Path(path)
        doc = json.loads((path / "eval.json" if path.is_dir() else path).read_text())
        for split, row in doc["splits"].items():
            card["metrics"][f"{name}/{split}"] = {"data": doc["data"], **_headline(row)}
    if latency:
        card["latency"] = json.loads(Path(latency).read_text())
    return card
