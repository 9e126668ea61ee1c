"""The lane service's fit with and without its marking memory, on driving sequences.

    .venv/bin/python benchmarks/lane_memory.py runs/lane_sequences [--set memory.keep_m=0.4]
    .venv/bin/python benchmarks/lane_memory.py runs/episode_frames --against fit.retry_starts.enabled=false

Sequences come from benchmarks/capture_lane_sequences.py: every frame of a drive at 30 frames/s,
its truth and the command that moved the robot on to the next frame. The detector is fed the
frames in order with the motion dead-reckoned from those commands through the robot's response
(shared/ego_motion.py, as the lane node does with the planner's commands), once with its memory
(services/lane/memory.py) and once without it (each frame alone). Per tile kind: the share of
on-road frames with an estimate (a frame with none counts against it) and the errors of those
estimates against the sim's lane pose. ``--against KEY=VALUE`` compares the memory's fit with the same
fit changed so, instead of with each frame alone (sequences from benchmarks/capture_episode_frames.py too:
a closed-loop episode's path).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path
from types import SimpleNamespace

import cv2
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.lane_accuracy import kind_group  # noqa: E402
from benchmarks.lane_curve_fit import errors, print_table  # noqa: E402
from services.lane.detector import DEFAULTS, LaneDetector  # noqa: E402
from shared.camera import Camera  # noqa: E402
from shared.ego_motion import EgoMotion, EgoMotionParams  # noqa: E402
from shared.params import load_params  # noqa: E402


def run(folders: list[Path], params: dict, table: dict, name: str, count: bool) -> float:
    """Feeds every sequence through one detector; adds its errors to ``table[group][name]``; ms a frame."""
    spent, frames = 0.0, 0
    for folder in folders:
        detector = LaneDetector(params)
        ego = EgoMotion(EgoMotionParams(camera_forward_m=0.0))  # the lane's ground points are axle-frame
        stamp = 0.0
        camera = None
        lines = (folder / "frames.jsonl").read_text().splitlines()
        for line in tqdm(lines, desc=f"{name}: {folder.name}", unit="frame", leave=False):
            row = json.loads(line)
            camera = camera or Camera.from_info(SimpleNamespace(**row["camera"]))
            bgr = cv2.imread(str(folder / row["file"]))
            motion = ego.step(stamp, wall_time=stamp)
            t0 = time.perf_counter()
            pose = detector.detect(bgr, camera, motion).pose
            spent += time.perf_counter() - t0
            frames += 1
            if row["lane_offset_m"] is not None and not row.get("off_road"):
                entry = table[kind_group(row["tile_kind"])]
                entry["frames"] += 1 if count else 0
                if pose.valid:
                    entry[name].append(errors(pose.lateral_m, pose.heading_rad,
                                              (row["lane_offset_m"], row["lane_heading_rad"])))
            ego.on_command(row["linear_mps"], row["angular_radps"], wall_time=stamp)
            stamp += row["dt"]
    return 1000 * spent / max(frames, 1)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("sequences", type=Path, help="folder from benchmarks/capture_lane_sequences.py")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a lane parameter")
    parser.add_argument("--maps", default="", help="comma-separated map folders (default: all)")
    parser.add_argument("--against", action="append", default=[], metavar="KEY=VALUE",
                        help="compare the memory's fit with it changed so (default: with each frame alone)")
    args = parser.parse_args(argv)
    folders = sorted(p for p in args.sequences.iterdir() if (p / "frames.jsonl").exists())
    if args.maps:
        folders = [f for f in folders if f.name in args.maps.split(",")]
    if not folders:
        parser.error(f"no sequences (a folder with frames.jsonl) in {args.sequences}")
    if args.against:
        fits = {"memory": [*args.set, "memory.enabled=true"],
                f"memory, {' '.join(args.against)}": [*args.set, "memory.enabled=true", *args.against]}
    else:
        fits = {"alone": [*args.set, "memory.enabled=false"], "memory": [*args.set, "memory.enabled=true"]}
    table = defaultdict(lambda: {"frames": 0, **{name: [] for name in fits}})
    ms = {name: run(folders, load_params(DEFAULTS, sets=sets), table, name, count=k == 0)
          for k, (name, sets) in enumerate(fits.items())}
    print_table(table, tuple(fits))
    print("detect(): " + ", ".join(f"{ms[name]:.1f} ms a frame ({name})" for name in fits))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
