"""Lane detector accuracy and speed against sim ground truth.

    .venv/bin/python benchmarks/lane_accuracy.py runs/lane_frames [--markdown] [--worst 10]

Reads a frame folder written by benchmarks/capture_lane_frames.py (JPEG frames
plus frames.jsonl of truth). Prints, over on-road frames, median |lateral
error| and |heading error| (all frames with an estimate, and by tile kind),
how often no estimate was given, the stop-line detection rate among frames
within 0.3 m of a stop line and false alarms among frames with none within
0.5 m, the no-estimate rate off the road, and frames/s at 640x480 on one core.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import defaultdict
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from services.lane.detector import DEFAULTS, LaneDetector  # noqa: E402
from shared.camera import Camera  # noqa: E402
from shared.params import load_params  # noqa: E402
from tools.eval import metrics  # noqa: E402

STOP_NEAR_M = 0.3  # the goal: detected within this distance of a stop line
STOP_CLEAR_M = 0.5  # a frame with no stop line this close counts for false alarms
STOP_TOLERANCE_M = 0.1  # a detection must also be this close to the truth


def load(folder: Path):
    rows = [json.loads(line) for line in (folder / "frames.jsonl").read_text().splitlines() if line.strip()]
    for row in rows:
        row["camera"] = Camera.from_info(SimpleNamespace(**row["camera"]))
    return rows


def nearest_visible(camera: Camera) -> float:
    """Ground distance ahead of the camera seen by the image's bottom row."""
    pt = np.array([[camera.width / 2, camera.height - 1]])
    return float(camera.to_ground(pt)[0][0, 0] - camera.forward_m)


def kind_group(kind: str) -> str:
    """The eval metrics' tile groups (one definition), with tiles outside the road called off-road here."""
    group = metrics.kind_group(kind)
    return "off-road" if group == "other" else group


def evaluate(folder: Path, detector: LaneDetector, worst: int = 0) -> dict:
    rows = load(folder)
    lat, head = defaultdict(list), defaultdict(list)
    missing = defaultdict(int)
    counted = defaultdict(int)
    stop_hits = stop_near = false_alarms = stop_clear = 0
    off_total = off_silent = under_camera = 0
    wrong_total = wrong_flagged = wrong_silent = 0
    dist_err = []
    errors = []
    for row in rows:
        bgr = cv2.imread(str(folder / row["file"]))
        det = detector.detect(bgr, row["camera"])
        pose = det.pose
        group = kind_group(row["tile_kind"])
        if row.get("wrong_way"):
            wrong_total += 1
            wrong_flagged += pose.status == "wrong_way"
            wrong_silent += not pose.valid
            continue
        if not row["on_road"]:
            off_total += 1
            off_silent += not pose.valid
            continue
        if row["lane_offset_m"] is not None:
            counted[group] += 1
            if pose.valid:
                el = abs(pose.lateral_m - row["lane_offset_m"])
                eh = abs(pose.heading_rad - row["lane_heading_rad"])
                lat[group].append(el)
                head[group].append(eh)
                errors.append((el + 0.1 * eh, row["file"], el, math.degrees(eh), pose.status))
            else:
                missing[group] += 1
        truth = row["stop_line_distance_m"]
        seen = det.stop_line.distance_m if det.stop_line else None
        if truth is not None and truth < nearest_visible(row["camera"]):
            under_camera += 1  # its near edge is below the bottom row: no single frame can show it
        elif truth is not None and truth <= STOP_NEAR_M:
            stop_near += 1
            if seen is not None and abs(seen - truth) <= STOP_TOLERANCE_M:
                stop_hits += 1
                dist_err.append(abs(seen - truth))
        elif truth is None or truth > STOP_CLEAR_M:
            stop_clear += 1
            false_alarms += seen is not None and seen <= STOP_NEAR_M
    all_lat = [v for g in lat.values() for v in g]
    all_head = [v for g in head.values() for v in g]
    result = dict(
        frames=len(rows),
        median_lateral_cm=100 * float(np.median(all_lat)) if all_lat else float("nan"),
        median_heading_deg=math.degrees(float(np.median(all_head))) if all_head else float("nan"),
        by_kind={g: dict(frames=counted[g], no_estimate=missing[g],
                         median_lateral_cm=100 * float(np.median(lat[g])) if lat[g] else float("nan"),
                         median_heading_deg=math.degrees(float(np.median(head[g]))) if head[g] else float("nan"),
                         p90_lateral_cm=100 * float(np.percentile(lat[g], 90)) if lat[g] else float("nan"))
                 for g in sorted(counted)},
        no_estimate_on_road=sum(missing.values()) / max(sum(counted.values()), 1),
        stop_detection_rate=stop_hits / max(stop_near, 1), stop_near_frames=stop_near,
        stop_median_error_cm=100 * float(np.median(dist_err)) if dist_err else float("nan"),
        stop_under_camera_frames=under_camera,
        stop_false_alarm_rate=false_alarms / max(stop_clear, 1), stop_clear_frames=stop_clear,
        wrong_way_frames=wrong_total, wrong_way_flagged=wrong_flagged / max(wrong_total, 1),
        wrong_way_no_estimate=wrong_silent / max(wrong_total, 1),
        off_road_frames=off_total, off_road_no_estimate=off_silent / max(off_total, 1),
    )
    if worst:
        result["worst"] = sorted(errors, reverse=True)[:worst]
    return result


def frames_per_second(folder: Path, detector: LaneDetector, seconds: float = 3.0) -> float:
    """Single-core throughput at 640x480 on the recorded frames, decode excluded."""
    rows = load(folder)[:200]
    frames = [(cv2.imread(str(folder / r["file"])), r["camera"]) for r in rows]
    assert all(f.shape[:2] == (480, 640) for f, _ in frames), "speed is measured at 640x480"
    for bgr, cam in frames[:20]:
        detector.detect(bgr, cam)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        bgr, cam = frames[n % len(frames)]
        detector.detect(bgr, cam)
        n += 1
    return n / (time.perf_counter() - t0)


def write_overlay(folder: Path, detector: LaneDetector, out: Path, names: list[str]) -> None:
    from services.lane import overlay
    rows = {r["file"]: r for r in load(folder)}
    tiles = []
    for name in names:
        bgr = cv2.imread(str(folder / name))
        tiles.append(overlay.draw(bgr, detector.detect(bgr, rows[name]["camera"]), rows[name]["camera"], detector.p))
    cv2.imwrite(str(out), np.hstack(tiles), [cv2.IMWRITE_JPEG_QUALITY, 85])


def markdown(r: dict, fps: float) -> str:
    goal = lambda ok: "yes" if ok else "**no**"  # noqa: E731
    lines = [
        "| measure | value | goal | met |", "|---|---|---|---|",
        f"| median \\|lateral error\\| | {r['median_lateral_cm']:.2f} cm | ≤ 2 cm | "
        f"{goal(r['median_lateral_cm'] <= 2)} |",
        f"| median \\|heading error\\| | {r['median_heading_deg']:.2f}° | ≤ 3° | "
        f"{goal(r['median_heading_deg'] <= 3)} |",
        f"| stop line detected, in view and within {STOP_NEAR_M} m ({r['stop_near_frames']} frames) | "
        f"{100 * r['stop_detection_rate']:.1f} % | ≥ 95 % | {goal(r['stop_detection_rate'] >= 0.95)} |",
        f"| stop-line false alarms elsewhere ({r['stop_clear_frames']} frames) | "
        f"{100 * r['stop_false_alarm_rate']:.1f} % | ≤ 2 % | {goal(r['stop_false_alarm_rate'] <= 0.02)} |",
        f"| frames/s at 640×480, one core | {fps:.0f} | ≥ 200 | {goal(fps >= 200)} |",
        "", "| tile kind | frames | no estimate | median \\|lateral\\| | p90 \\|lateral\\| | median \\|heading\\| |",
        "|---|---|---|---|---|---|",
    ]
    for g, k in r["by_kind"].items():
        lines.append(f"| {g} | {k['frames']} | {k['no_estimate']} | {k['median_lateral_cm']:.2f} cm | "
                     f"{k['p90_lateral_cm']:.2f} cm | {k['median_heading_deg']:.2f}° |")
    lines.append(f"\nFacing against the lane ({r['wrong_way_frames']} frames): status wrong_way in "
                 f"{100 * r['wrong_way_flagged']:.0f} %, no pose given in {100 * r['wrong_way_no_estimate']:.0f} %. "
                 f"On-road frames with no estimate: {100 * r['no_estimate_on_road']:.0f} %.")
    lines.append(f"Off-road frames ({r['off_road_frames']}) given no estimate: "
                 f"{100 * r['off_road_no_estimate']:.0f} %. "
                 f"Median stop-line distance error when detected: {r['stop_median_error_cm']:.1f} cm. "
                 f"Frames with the stop line already under the camera (not counted): {r['stop_under_camera_frames']}.")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folder", type=Path, nargs="?", default=Path("runs/lane_frames"))
    parser.add_argument("--markdown", action="store_true", help="print the docs/lane.md table")
    parser.add_argument("--worst", type=int, default=0, help="list the N worst frames")
    parser.add_argument("--no-speed", action="store_true")
    parser.add_argument("--overlay", nargs="+", metavar=("OUT", "FRAME"),
                        help="write the debug overlays of FRAME files (side by side) to OUT and exit")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    detector = LaneDetector(load_params(DEFAULTS))
    if args.overlay:
        write_overlay(args.folder, detector, Path(args.overlay[0]), args.overlay[1:])
        return 0
    r = evaluate(args.folder, detector, args.worst)
    fps = float("nan") if args.no_speed else frames_per_second(args.folder, detector)
    if args.markdown:
        print(markdown(r, fps))
    else:
        for key, value in r.items():
            print(f"{key}: {value}")
        print(f"frames_per_second: {fps:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
