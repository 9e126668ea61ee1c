"""Write tests/data/lane_sequence*: a stretch of a driving sequence for the lane memory's tests.

    .venv/bin/python tests/make_lane_sequence_fixture.py runs/lane_sequences/udem1 --first 70 --last 200
    .venv/bin/python tests/make_lane_sequence_fixture.py runs/episode_frames/TTIC_ripltown_s11 \
        --first 1650 --last 1730 --out tests/data/lane_sequence_bend_entry

The frames come from benchmarks/capture_lane_sequences.py (the real sim, its autopilot driving udem1's
first left bend) or benchmarks/capture_episode_frames.py (a closed-loop episode's path rendered again).
Every ``--step``-th frame is kept at half size, and only
the rows the lane detector reads (below the row where the ground is ``image.max_distance_m`` away): the
rows above are black when the test loads them, which no colour mask takes for a marking. Each row of
frames.jsonl keeps the truth and the commands that moved the robot from that frame to the next kept one.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from types import SimpleNamespace

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from services.lane.detector import DEFAULTS, LaneDetector  # noqa: E402
from shared.camera import Camera  # noqa: E402
from shared.params import load_params  # noqa: E402

OUT = Path(__file__).resolve().parent / "data" / "lane_sequence"
WIDTH, HEIGHT = 320, 240


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("sequence", type=Path, help="one map's folder of capture_lane_sequences.py")
    parser.add_argument("--first", type=int, required=True)
    parser.add_argument("--last", type=int, required=True)
    parser.add_argument("--step", type=int, default=2)
    parser.add_argument("--quality", type=int, default=75)
    parser.add_argument("--out", type=Path, default=OUT, help=f"the fixture folder (default {OUT})")
    args = parser.parse_args(argv)
    rows = [json.loads(line) for line in (args.sequence / "frames.jsonl").read_text().splitlines()]
    if not 0 <= args.first < args.last < len(rows):
        parser.error(f"--first/--last must lie within the sequence's {len(rows)} frames")
    camera = Camera.from_info(SimpleNamespace(**rows[0]["camera"]))
    _, _, crop = LaneDetector(load_params(DEFAULTS)).geometry(camera, WIDTH, HEIGHT)
    out = args.out
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    out_rows = []
    for i in range(args.first, args.last + 1, args.step):
        row = rows[i]
        small = cv2.resize(cv2.imread(str(args.sequence / row["file"])), (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
        name = f"{i:05d}.jpg"
        cv2.imwrite(str(out / name), small[crop:], [cv2.IMWRITE_JPEG_QUALITY, args.quality])
        commands = [[r["linear_mps"], r["angular_radps"], r["dt"]] for r in rows[i:min(i + args.step, len(rows))]]
        out_rows.append({"file": name, "crop_row": crop, "width": WIDTH, "height": HEIGHT,
                         "tile_kind": row["tile_kind"], "lane_offset_m": row["lane_offset_m"],
                         "lane_heading_rad": row["lane_heading_rad"], "commands": commands})
    meta = {"source": f"{args.sequence.name} frames {args.first}-{args.last} every {args.step}",
            "camera": rows[0]["camera"]}
    (out / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    (out / "frames.jsonl").write_text("".join(json.dumps(r) + "\n" for r in out_rows))
    size = sum(p.stat().st_size for p in out.iterdir())
    print(f"{len(out_rows)} frames, {size / 1e3:.0f} kB in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
