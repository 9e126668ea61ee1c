"""A tracker mode against sim ground truth: accuracy by range, detection rate, speed.

    .venv/bin/python -m benchmarks.tracker_accuracy --mode aruco runs/aruco/*.dfrec \\
        --plot docs/aruco_error_vs_range.png --markdown docs/aruco_table.md

Reads recordings (``duckiefollow dataset`` or ``duckiefollow record`` output:
camera, camera info and sim truth), runs the mode's pure estimator (built as the
tracker service builds it, from defaults.yaml's group for the mode and the
mode's own options) on every frame in order (so history works as it does
live), and compares with GroundTruth: distance, bearing and yaw error, detection
rate where the marker is visible, false detections where it is not. Speed is
timed separately on the same frames with the mode's thread settings, once per
variant the mode has (ArUco: with the search window around last frame's marker,
as the service runs, and searching the whole frame every time, the worst case,
as after losing the marker).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from services.tracker import modes
from services.tracker.node import DEFAULTS
from services.tracker.threads import Threads
from shared import params as params_mod
from shared.camera import Camera
from shared.images import to_bgr
from shared.recording import frames_with_truth

GOALS = {"distance_cm": 2.0, "yaw_deg": 5.0, "bearing_deg": 2.0, "detection_rate": 0.95, "fps": 300.0}
RANGE_EDGES_M = (0.0, 0.25, 0.45, 0.70, 1.00, 1.50)  # shared.bins edges, plus a band beyond 1 m
# Per mode, what the speed rows time: (label, overrides of the mode's group). The
# first row is the one held to the goal. A mode not listed is timed as configured.
TIMING = {"aruco": [("search window", {}), ("whole-frame search every frame", {"roi_margin": 0.0})]}
TITLES = {"aruco": "ArUco tracker vs sim ground truth (DICT_4X4_50, 5 cm, 640×480)"}


@dataclass
class Row:
    recording: str
    seq: int
    distance_m: float  # truth
    visible: bool  # truth: the marker is in view and faces the camera
    found: bool
    distance_error_m: Optional[float] = None  # estimate - truth
    bearing_error_deg: Optional[float] = None
    yaw_error_deg: Optional[float] = None
    corner_error_px: Optional[float] = None  # mean over the 4 corners, against projected truth
    ambiguous: bool = False


def _wrap_deg(rad: float) -> float:
    return math.degrees(math.atan2(math.sin(rad), math.cos(rad)))


TIMING_FRAMES_PER_RECORDING = 200  # consecutive, so the search window behaves as live


def evaluate(paths: list[Path], mode: modes.Mode, group: dict) -> tuple[list[Row], list[tuple[np.ndarray, Camera]]]:
    rows, frames = [], []
    for path in paths:
        estimator = mode.build(group)  # fresh history per episode
        kept = 0
        for frame in frames_with_truth(path):
            truth = frame.truth
            if truth is None or frame.info is None:
                continue
            bgr = to_bgr(frame.image)
            camera = Camera.from_info(frame.info).scaled_to(bgr.shape[1], bgr.shape[0])
            if kept < TIMING_FRAMES_PER_RECORDING:
                frames.append((bgr, camera))
                kept += 1
            est = estimator.estimate(bgr, camera, frame.image.stamp)
            row = Row(path.name, frame.image.seq, truth.leader_distance_m, truth.marker_visible, est.found,
                      ambiguous=est.ambiguous)
            if est.found and truth.marker_visible:
                row.distance_error_m = est.distance_m - truth.leader_distance_m
                row.bearing_error_deg = _wrap_deg(est.bearing_rad - truth.leader_bearing_rad)
                row.yaw_error_deg = _wrap_deg(est.yaw_rad - truth.leader_yaw_rad)
                if truth.marker_corners and est.corners:
                    row.corner_error_px = float(np.mean(np.linalg.norm(
                        np.asarray(est.corners) - np.asarray(truth.marker_corners), axis=1)))
            rows.append(row)
    return rows, frames


def time_frames(frames, mode: modes.Mode, group: dict, repeats: int = 3) -> float:
    """Best-of-``repeats`` mean ms per frame of ``estimate`` (for ArUco: gray, detect, pose)."""
    best = math.inf
    for _ in range(repeats):
        estimator = mode.build(group)
        start = time.perf_counter()
        for i, (bgr, camera) in enumerate(frames):
            estimator.estimate(bgr, camera, i / 30.0)
        best = min(best, (time.perf_counter() - start) / max(len(frames), 1) * 1000.0)
    return best


def _median_abs(values) -> Optional[float]:
    values = [abs(v) for v in values if v is not None]
    return statistics.median(values) if values else None


def summarize(rows: list[Row], lo: float, hi: float) -> dict:
    band = [r for r in rows if r.visible and lo <= r.distance_m < hi]
    found = [r for r in band if r.found]
    d = _median_abs(r.distance_error_m for r in found)
    return {
        "range_m": [lo, hi], "visible_frames": len(band), "detected": len(found),
        "detection_rate": len(found) / len(band) if band else None,
        "distance_cm": None if d is None else d * 100.0,
        "bearing_deg": _median_abs(r.bearing_error_deg for r in found),
        "yaw_deg": _median_abs(r.yaw_error_deg for r in found),
        "yaw_p90_deg": (float(np.percentile([abs(r.yaw_error_deg) for r in found], 90)) if found else None),
        "corner_px": _median_abs(r.corner_error_px for r in found),
        "ambiguous_share": (sum(r.ambiguous for r in found) / len(found)) if found else None,
    }


def _fmt(value, digits=2) -> str:
    if value is None:
        return "–"
    return f"{value:.{digits}f}"


def _speed_rows(speeds: list[tuple[str, float]], frame_size: tuple[int, int], threads: int) -> list[str]:
    """One table row per timed variant; the first carries the frame size, threads and the goal."""
    rows = []
    for i, (label, ms) in enumerate(speeds):
        if i == 0:
            head = f"{frame_size[0]}×{frame_size[1]}, {threads} thread{'' if threads == 1 else 's'}, {label}"
            rows.append(f"| frames/s, {head} | {1000 / ms:.0f} ({ms:.2f} ms) | ≥ {GOALS['fps']:.0f} |")
        else:
            rows.append(f"| frames/s, {label} | {1000 / ms:.0f} ({ms:.2f} ms) | |")
    return rows


def markdown(summary_1m: dict, bands: list[dict], false_positives: int, not_visible: int,
             speed_rows: list[str], n_frames: int, recordings: list[str]) -> str:
    s = summary_1m
    rate = s["detection_rate"]
    lines = [
        f"Over {n_frames} sim frames from {len(recordings)} recordings ({', '.join(recordings)}); "
        f"errors are medians of |estimate − truth| over frames where the marker is visible and detected.",
        "",
        "| within 1 m | measured | goal |",
        "|---|---|---|",
        f"| distance error | {_fmt(s['distance_cm'])} cm | ≤ {GOALS['distance_cm']:.0f} cm |",
        f"| relative-yaw error | {_fmt(s['yaw_deg'])}° (p90 {_fmt(s['yaw_p90_deg'], 1)}°) | "
        f"≤ {GOALS['yaw_deg']:.0f}° |",
        f"| bearing error | {_fmt(s['bearing_deg'], 3)}° | ≤ {GOALS['bearing_deg']:.0f}° |",
        f"| detection rate (marker visible) | {_fmt(100 * rate if rate is not None else None, 1)} % "
        f"({s['detected']}/{s['visible_frames']}) | ≥ {100 * GOALS['detection_rate']:.0f} % |",
        *speed_rows,
        f"| false detections (marker not visible) | {false_positives}/{not_visible} | |",
        "",
        "| range (m) | frames | detected | distance (cm) | bearing (°) | yaw (°) | yaw p90 (°) | corner (px) "
        "| ambiguous |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for b in bands:
        rate = b["detection_rate"]
        lines.append(
            f"| {b['range_m'][0]:.2f}–{b['range_m'][1]:.2f} | {b['visible_frames']} | "
            f"{_fmt(None if rate is None else 100 * rate, 1)} % | {_fmt(b['distance_cm'])} | "
            f"{_fmt(b['bearing_deg'], 3)} | {_fmt(b['yaw_deg'])} | {_fmt(b['yaw_p90_deg'], 1)} | "
            f"{_fmt(b['corner_px'])} | "
            f"{_fmt(None if b['ambiguous_share'] is None else 100 * b['ambiguous_share'], 0)} % |")
    return "\n".join(lines) + "\n"


def plot(rows: list[Row], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    found = [r for r in rows if r.found and r.visible and r.distance_error_m is not None]
    rng = np.array([r.distance_m for r in found])
    series = [
        ("|distance error| (cm)", np.array([abs(r.distance_error_m) * 100 for r in found]), GOALS["distance_cm"]),
        ("|bearing error| (°)", np.array([abs(r.bearing_error_deg) for r in found]), GOALS["bearing_deg"]),
        ("|relative-yaw error| (°)", np.array([abs(r.yaw_error_deg) for r in found]), GOALS["yaw_deg"]),
    ]
    fig, axes = plt.subplots(len(series) + 1, 1, figsize=(7, 10), sharex=True)
    edges = np.arange(0.1, max(1.5, rng.max() if len(rng) else 1.5) + 0.1, 0.1)
    centres = (edges[:-1] + edges[1:]) / 2
    for ax, (label, err, goal) in zip(axes, series):
        ax.scatter(rng, err, s=4, alpha=0.35, color="tab:blue", label="frame")
        medians = [np.median(err[(rng >= a) & (rng < b)]) if np.any((rng >= a) & (rng < b)) else np.nan
                   for a, b in zip(edges[:-1], edges[1:])]
        ax.plot(centres, medians, color="tab:red", marker="o", label="median per 10 cm")
        ax.axhline(goal, color="gray", linestyle="--", label="goal (median, ≤ 1 m)")
        ax.set_ylabel(label)
        # Linear, cut at the 95th percentile: the few flipped yaws would squash the rest.
        top = max(3 * goal, float(np.percentile(err, 95)) * 1.2) if len(err) else 3 * goal
        ax.set_ylim(0, top)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    visible = [r for r in rows if r.visible]
    vr = np.array([r.distance_m for r in visible])
    vf = np.array([r.found for r in visible])
    rates = [vf[(vr >= a) & (vr < b)].mean() * 100 if np.any((vr >= a) & (vr < b)) else np.nan
             for a, b in zip(edges[:-1], edges[1:])]
    axes[-1].bar(centres, rates, width=0.08, color="tab:green")
    axes[-1].axhline(95, color="gray", linestyle="--")
    axes[-1].set_ylabel("detected (%)")
    axes[-1].set_ylim(0, 105)
    axes[-1].set_xlabel("true distance, camera to marker (m)")
    axes[-1].axvline(1.0, color="k", linewidth=0.8)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("recordings", nargs="+", type=Path)
    parser.add_argument("--mode", choices=sorted(modes.MODES), default="aruco",
                        help="the tracker mode to measure (default aruco)")
    parser.add_argument("--max-range", type=float, default=1.0, help="acceptance range, metres")
    parser.add_argument("--plot", type=Path, default=None, help="write the error-vs-range PNG here")
    parser.add_argument("--markdown", type=Path, default=None, help="write the results table here")
    parser.add_argument("--json", type=Path, default=None, help="write the summary as JSON here")
    parser.add_argument("--no-timing", action="store_true")
    params_mod.add_param_args(parser)
    modes.add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        group = modes.mode_params(args.mode, params_mod.load_params(DEFAULTS, args.params, args.set), args)
    except ValueError as err:
        parser.error(str(err))
    mode = modes.MODES[args.mode]

    rows, frames = evaluate(args.recordings, mode, group)
    if not rows:
        print("no frames with ground truth in those recordings", file=sys.stderr)
        return 2
    within = summarize(rows, 0.0, args.max_range)
    bands = [summarize(rows, lo, hi) for lo, hi in zip(RANGE_EDGES_M[:-1], RANGE_EDGES_M[1:])]
    unseen = [r for r in rows if not r.visible]
    false_positives = sum(r.found for r in unseen)
    variants = TIMING.get(args.mode, [("as configured", {})])
    speeds = [(label, float("nan") if args.no_timing else time_frames(frames, mode, dict(group, **overrides)))
              for label, overrides in variants]
    frame_size = (frames[0][0].shape[1], frames[0][0].shape[0])
    table = markdown(within, bands, false_positives, len(unseen),
                     _speed_rows(speeds, frame_size, Threads.from_params(group.get("threads")).opencv), len(rows),
                     sorted({r.recording for r in rows}))
    print(table)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(table)
    if args.plot:
        plot(rows, args.plot, TITLES.get(args.mode, f"{args.mode} tracker vs sim ground truth"))
        print(f"plot: {args.plot}")
    if args.json:
        args.json.write_text(json.dumps({"within": within, "bands": bands, "false_positives": false_positives,
                                         "mode": args.mode, "timing_ms": dict(speeds),
                                         "rows": [asdict(r) for r in rows]}, indent=1))
    ok = (within["detection_rate"] is not None and within["detection_rate"] >= GOALS["detection_rate"]
          and (within["distance_cm"] or math.inf) <= 100.0)  # the hard bound: within 1 m
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
