"""Copy a few captured sim frames, with their truth, into tests/data/lane (kept small).

    .venv/bin/python benchmarks/lane_fixtures.py runs/lane_frames runs/lane_wrongway

Picks by truth alone, not by how the detector does: per paper map the first
straight-tile frames with |heading| < 10 deg, frames 0.12-0.3 m before a stop
line, off-road frames, and frames facing against the lane. JPEG quality 80.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import cv2

OUT = Path(__file__).resolve().parent.parent / "tests/data/lane"


def pick(rows: list[dict]) -> list[tuple[str, dict]]:
    chosen, per_map = [], {}
    for r in rows:
        straight = r["tile_kind"].startswith("straight") and r["lane_offset_m"] is not None
        if straight and abs(math.degrees(r["lane_heading_rad"])) < 10 and r["stop_line_distance_m"] is None:
            if per_map.get(r["map"], 0) < 1:
                per_map[r["map"]] = per_map.get(r["map"], 0) + 1
                chosen.append(("lane", r))
    stops = [r for r in rows if r["stop_line_distance_m"] and 0.12 <= r["stop_line_distance_m"] <= 0.3]
    chosen += [("stop", r) for r in stops[:3]]
    # Off-road on grass: nothing that looks like road near the robot. (Off-road
    # asphalt beside a road is a known weakness, see docs/lane.md.)
    off = [r for r in rows if not r["on_road"] and r["tile_kind"] == "grass"]
    chosen += [("off_road", r) for r in off[:3]]
    wrong = [r for r in rows if r.get("wrong_way")]
    chosen += [("wrong_way", r) for r in wrong[:2]]
    return chosen


def main(argv=None) -> int:
    folders = [Path(p) for p in (argv or sys.argv[1:])]
    OUT.mkdir(parents=True, exist_ok=True)
    lines = []
    for folder in folders:
        rows = [json.loads(l) for l in (folder / "frames.jsonl").read_text().splitlines() if l.strip()]
        for role, r in pick(rows):
            name = f"{role}_{r['file']}"
            img = cv2.imread(str(folder / r["file"]))
            cv2.imwrite(str(OUT / name), img, [cv2.IMWRITE_JPEG_QUALITY, 80])
            lines.append(json.dumps(dict(r, file=name, role=role)))
    (OUT / "frames.jsonl").write_text("\n".join(lines) + "\n")
    print(f"{len(lines)} frames, {sum(p.stat().st_size for p in OUT.iterdir()) / 1e3:.0f} kB in {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
