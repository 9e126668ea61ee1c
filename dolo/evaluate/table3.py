"""Our Table III beside the paper's: rows from eval.json files, one table per evaluated split."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from dolo.evaluate.run import TABLE_HEADER, metric_cells

# The paper's Table III (mAP@0.5, mAP@0.5:0.95, class P, R, distance P, R, rotation P, R); no continuous heads.
PAPER_ROWS = (
    ("paper: CE, 100 epochs", ("0.84", "0.50", "0.82", "0.72", "0.36", "0.11", "0.12", "0.14")),
    ("paper: CLL, 50 epochs", ("0.994", "0.802", "0.82", "0.722", "0.121", "0.139", "0.36", "0.107")),
    ("paper: CE + domain adaptation, 25+50 epochs", ("0.704", "0.264", "0.53", "0.59", "0.07", "0.11", "0.13",
                                                     "0.15")),
)


def parse_row(text: str) -> tuple[str, Path]:
    """'LABEL=path/to/eval.json' -> (label, path)."""
    if "=" not in text:
        raise ValueError(f"--row takes LABEL=EVAL_JSON, not {text!r}")
    label, path = text.rsplit("=", 1)
    path = Path(path)
    if path.is_dir():
        path = path / "eval.json"
    if not path.is_file():
        raise FileNotFoundError(f"--row {label!r}: no evaluation at {path} (run duckiefollow dolo eval first)")
    return label, path


def table3_markdown(rows: Sequence[tuple[str, Path]]) -> str:
    docs = [(label, json.loads(Path(path).read_text())) for label, path in rows]
    splits = []
    for _, doc in docs:
        splits += [s for s in doc["splits"] if s not in splits]
    header = "| model | " + " | ".join(TABLE_HEADER) + " |\n|" + "---|" * (len(TABLE_HEADER) + 1)
    parts = []
    for split in splits:
        sources = sorted({doc["data"] for _, doc in docs if split in doc["splits"]})
        lines = [f"### {split} (of {', '.join(sources)})", "", header]
        lines += [f"| {name} | " + " | ".join([*cells, "–", "–"]) + " |" for name, cells in PAPER_ROWS]
        for label, doc in docs:
            if split in doc["splits"]:
                lines.append(f"| {label} | " + " | ".join(metric_cells(doc["splits"][split])) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"
