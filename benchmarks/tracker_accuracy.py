"""Tracker modes against sim ground truth: accuracy by range, detection rate, speed.

    .venv/bin/python -m benchmarks.tracker_accuracy --mode aruco runs/aruco/*.dfrec \\
        --plot docs/aruco_error_vs_range.png --markdown docs/aruco_table.md
    .venv/bin/python -m benchmarks.tracker_accuracy --mode aruco,dolo runs/trk/*.dfrec \\
        --plot docs/trackers_error_vs_range.png --markdown /tmp/trackers_table.md

Reads recordings (``duckiefollow dataset`` or ``duckiefollow record`` output:
camera, camera info and sim truth), runs the mode's pure estimator (built as the
tracker service builds it, from defaults.yaml's group for the mode and the
mode's own options) on every frame in order (so history works as it does
live), and compares with GroundTruth: distance, bearing and yaw error, detection
rate where the leader is visible, false detections where it is not. Speed is
timed separately on the same frames with the mode's thread settings, once per
variant the mode has (ArUco: with the search window around last frame's marker,
as the service runs, and searching the whole frame every time, the worst case,
as after losing the marker).

"Visible" is each mode's own rule (``VISIBLE_BY``): for ArUco the truth's
``marker_visible`` (the marker in view and facing the camera: what it can see at
all), for DOLO, which detects the robot, ``leader_visible`` (the robot in view).
Several modes (``--mode aruco,dolo``) run on the very same frames, each with its
own estimator and history, and print one side-by-side table; one mode prints the
table docs/aruco.md cites. ``evaluate_modes`` is the one evaluation, shared with
benchmarks/tracker_figures.py (the paper's Figures 4 and 5).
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
from tools.eval.plots import COLOURS, VISIBLE_BY, VISIBLE_LABEL, colour, error_vs_range, visible_by  # noqa: F401

GOALS = {"distance_cm": 2.0, "yaw_deg": 5.0, "bearing_deg": 2.0, "detection_rate": 0.95, "fps": 300.0}
RANGE_EDGES_M = (0.0, 0.25, 0.45, 0.70, 1.00, 1.50)  # shared.bins edges, plus a band beyond 1 m
# Per mode, what the speed rows time: (label, overrides of the mode's group). The
# first row is the one held to the goal. A mode not listed is timed as configured.
TIMING = {"aruco": [("search window", {}), ("whole-frame search every frame", {"roi_margin": 0.0})]}
TITLES = {"aruco": "ArUco tracker vs sim ground truth (DICT_4X4_50, 5 cm, 640×480)"}
# Which truth flag says a mode could see the leader (ArUco the marker, DOLO the robot), each mode's
# colour and the Figure 5 drawer are tools/eval/plots.py's, shared with the eval's reports.


@dataclass
class Row:
    recording: str
    seq: int
    distance_m: float  # truth
    visible: bool  # truth, by the mode's rule (VISIBLE_BY): ArUco the marker, DOLO the robot
    found: bool
    distance_error_m: Optional[float] = None  # estimate - truth
    bearing_error_deg: Optional[float] = None
    yaw_error_deg: Optional[float] = None
    corner_error_px: Optional[float] = None  # mean over the 4 corners, against projected truth
    ambiguous: bool = False
    # For plots over time (benchmarks/tracker_figures.py): the truth and the estimate themselves.
    stamp: float = 0.0
    leader_visible: bool = False
    marker_visible: bool = False
    bearing_rad: float = 0.0  # truth
    yaw_rad: float = 0.0  # truth
    est_distance_m: Optional[float] = None  # None: not found
    est_bearing_rad: Optional[float] = None
    est_yaw_rad: Optional[float] = None
    processing_ms: float = 0.0  # this frame's estimate() in the evaluation pass (not the timed figure)
    leader_in_intersection: bool = False
    leader_turn: str = ""  # the turn of a leader's intersection "enter" event on this frame, if any


def _wrap_deg(rad: float) -> float:
    return math.degrees(math.atan2(math.sin(rad), math.cos(rad)))


TIMING_FRAMES_PER_RECORDING = 200  # consecutive, so the search window behaves as live


def _row(recording: str, frame, est, mode_name: str, ms: float) -> Row:
    truth = frame.truth
    visible = bool(getattr(truth, visible_by(mode_name)))
    row = Row(recording, frame.image.seq, truth.leader_distance_m, visible, est.found, ambiguous=est.ambiguous,
              stamp=frame.image.stamp, leader_visible=truth.leader_visible, marker_visible=truth.marker_visible,
              bearing_rad=truth.leader_bearing_rad, yaw_rad=truth.leader_yaw_rad, processing_ms=ms,
              leader_in_intersection=truth.leader_in_intersection,
              leader_turn=next((e.turn for e in truth.events if e.robot == "leader" and e.kind == "enter"), ""))
    if est.found:
        row.est_distance_m, row.est_bearing_rad, row.est_yaw_rad = est.distance_m, est.bearing_rad, est.yaw_rad
    if est.found and visible:
        row.distance_error_m = est.distance_m - truth.leader_distance_m
        row.bearing_error_deg = _wrap_deg(est.bearing_rad - truth.leader_bearing_rad)
        row.yaw_error_deg = _wrap_deg(est.yaw_rad - truth.leader_yaw_rad)
        if truth.marker_corners and est.corners:
            row.corner_error_px = float(np.mean(np.linalg.norm(
                np.asarray(est.corners) - np.asarray(truth.marker_corners), axis=1)))
    return row


def evaluate_modes(paths: list[Path], setups: dict[str, tuple[modes.Mode, dict]],
                   timing_frames: int = TIMING_FRAMES_PER_RECORDING,
                   ) -> tuple[dict[str, list[Row]], list[tuple[np.ndarray, Camera]]]:
    """Every mode of ``setups`` (name -> (mode, its group)) on the very same frames, in order,
    each with a fresh estimator per recording (history as live). Returns each mode's rows (one
    per frame with truth, the same frames in the same order for every mode) and the first
    ``timing_frames`` frames of each recording, for ``time_frames``. A row's recording is the
    file's name, with its folder's where two recordings have the same name."""
    rows: dict[str, list[Row]] = {name: [] for name in setups}
    frames = []
    names = [p.name for p in paths]
    labels = [p.name if names.count(p.name) == 1 else f"{p.parent.name}/{p.name}" for p in paths]
    for path, label in zip(paths, labels):
        estimators = {name: mode.build(group) for name, (mode, group) in setups.items()}
        kept = 0
        for frame in frames_with_truth(path):
            if frame.truth is None or frame.info is None:
                continue
            bgr = to_bgr(frame.image)
            camera = Camera.from_info(frame.info).scaled_to(bgr.shape[1], bgr.shape[0])
            if kept < timing_frames:
                frames.append((bgr, camera))
                kept += 1
            for name, estimator in estimators.items():
                start = time.perf_counter()
                est = estimator.estimate(bgr, camera, frame.image.stamp)
                ms = (time.perf_counter() - start) * 1000.0
                rows[name].append(_row(label, frame, est, name, ms))
    return rows, frames


def evaluate(paths: list[Path], mode: modes.Mode, group: dict) -> tuple[list[Row], list[tuple[np.ndarray, Camera]]]:
    """One mode: ``evaluate_modes`` with a table of one."""
    rows, frames = evaluate_modes(paths, {mode.name: (mode, group)})
    return rows[mode.name], frames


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


def _p90_abs(values) -> Optional[float]:
    values = [abs(v) for v in values if v is not None]
    return float(np.percentile(values, 90)) if values else None


def summarize(rows: list[Row], lo: float, hi: float) -> dict:
    band = [r for r in rows if r.visible and lo <= r.distance_m < hi]
    found = [r for r in band if r.found]
    unseen = [r for r in rows if not r.visible and lo <= r.distance_m < hi]
    d = _median_abs(r.distance_error_m for r in found)
    d90 = _p90_abs(r.distance_error_m for r in found)
    return {
        "range_m": [lo, hi], "visible_frames": len(band), "detected": len(found),
        "detection_rate": len(found) / len(band) if band else None,
        "distance_cm": None if d is None else d * 100.0,
        "distance_p90_cm": None if d90 is None else d90 * 100.0,
        "bearing_deg": _median_abs(r.bearing_error_deg for r in found),
        "bearing_p90_deg": _p90_abs(r.bearing_error_deg for r in found),
        "yaw_deg": _median_abs(r.yaw_error_deg for r in found),
        "yaw_p90_deg": (float(np.percentile([abs(r.yaw_error_deg) for r in found], 90)) if found else None),
        "corner_px": _median_abs(r.corner_error_px for r in found),
        "ambiguous_share": (sum(r.ambiguous for r in found) / len(found)) if found else None,
        "not_visible_frames": len(unseen), "false_detections": sum(r.found for r in unseen),
        # Like for like across modes: the frames where the marker is visible, whatever the mode's rule.
        "marker_visible_frames": sum(r.marker_visible for r in rows if lo <= r.distance_m < hi),
        "detected_marker_visible": sum(r.found and r.marker_visible for r in rows if lo <= r.distance_m < hi),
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


def _threads(group: dict, mode_name: str) -> str:
    threads = Threads.from_params(group.get("threads"))
    if "onnx_intra_op" in (group.get("threads") or {}):  # a neural mode's group names its onnxruntime threads
        return f"{threads.onnx_intra_op} onnx + {threads.opencv} OpenCV"
    return f"{threads.opencv} OpenCV"


def _med_p90(median, p90, digits: int, unit: str) -> str:
    if median is None:
        return "–"
    return f"{median:.{digits}f}{unit} ({p90:.{digits}f})"


def _rate_of(found: int, frames: int) -> str:
    return f"{100 * found / frames:.1f} % ({found}/{frames})" if frames else "–"


def _rate(s: dict) -> str:
    return _rate_of(s["detected"], s["visible_frames"])


def compare_bands(rows: list[Row], max_range: float) -> list[dict]:
    """The side-by-side table's range bands: RANGE_EDGES_M (with ``max_range`` an edge), the last open-ended."""
    edges = [e for e in RANGE_EDGES_M if e < max_range] + [max_range] + [e for e in RANGE_EDGES_M if e > max_range]
    edges = sorted(set(edges)) + [math.inf]
    return [summarize(rows, lo, hi) for lo, hi in zip(edges[:-1], edges[1:])]


def compare_markdown(rows: dict[str, list[Row]], speeds: dict[str, list[tuple[str, float]]],
                     groups: dict[str, dict], max_range: float = 1.0) -> str:
    """One table, a column per mode within ``max_range`` and beyond, then one row per mode and
    range band. ``speeds``: each mode's timed variants (label, ms per frame)."""
    names = list(rows)
    first = rows[names[0]]
    n_frames = len(first)
    recordings = sorted({r.recording for r in first})
    within = {n: summarize(rows[n], 0.0, max_range) for n in names}
    beyond = {n: summarize(rows[n], max_range, math.inf) for n in names}
    cols = [(n, within[n]) for n in names] + [(n, beyond[n]) for n in names]
    head = ([f"{n} ≤ {max_range:g} m" for n in names] + [f"{n} > {max_range:g} m" for n in names])
    lines = [
        f"{' and '.join(names)} on the very same {n_frames} sim frames from {len(recordings)} recordings "
        f"({', '.join(recordings)}). Errors are |estimate − truth| over frames where the mode's visibility rule "
        f"holds and it found the leader: median (p90). Distance: camera to the rear marker's centre, for both.",
        "",
        "| | " + " | ".join(head) + " |",
        "|---|" + "---|" * len(cols),
        "| leader counted visible when | " + " | ".join(VISIBLE_LABEL[visible_by(n)] for n, _ in cols) + " |",
        "| detection rate (by that rule) | " + " | ".join(_rate(s) for _, s in cols) + " |",
        "| detection rate where the marker is visible (same frames for all) | "
        + " | ".join(_rate_of(s["detected_marker_visible"], s["marker_visible_frames"]) for _, s in cols) + " |",
        "| distance error, cm | " + " | ".join(_med_p90(s["distance_cm"], s["distance_p90_cm"], 2, "")
                                             for _, s in cols) + " |",
        "| bearing error, ° | " + " | ".join(_med_p90(s["bearing_deg"], s["bearing_p90_deg"], 2, "")
                                           for _, s in cols) + " |",
        "| yaw error, ° | " + " | ".join(_med_p90(s["yaw_deg"], s["yaw_p90_deg"], 1, "") for _, s in cols) + " |",
        "| false detections (found, not visible) | "
        + " | ".join(f"{s['false_detections']}/{s['not_visible_frames']}" for _, s in cols) + " |",
    ]
    timed = [speeds.get(n) or [] for n in names]
    if any(timed):
        cells = []
        for n, variants in zip(names, timed):
            if variants and math.isfinite(variants[0][1]):
                cells.append(f"{variants[0][1]:.2f} ({_threads(groups[n], n)}, {variants[0][0]})")
            else:
                cells.append("–")
        lines.append("| processing, ms per frame (all ranges) | " + " | ".join(cells + cells) + " |")
    extra = [f"{n} {label}: {ms:.2f} ms" for n, variants in zip(names, timed) for label, ms in variants[1:]
             if math.isfinite(ms)]
    if extra:
        lines += ["", "Also timed: " + "; ".join(extra) + "."]
    lines += [
        "",
        "| range (m) | mode | visible frames | detected | distance (cm) | bearing (°) | yaw (°) | false detections |",
        "|---|---|---|---|---|---|---|---|",
    ]
    bands = {n: compare_bands(rows[n], max_range) for n in names}
    for i in range(len(bands[names[0]])):
        for n in names:
            b = bands[n][i]
            lo, hi = b["range_m"]
            rng = f"{lo:.2f}–{hi:.2f}" if math.isfinite(hi) else f"≥ {lo:.2f}"
            lines.append(
                f"| {rng} | {n} | {b['visible_frames']} | {_rate(b)} | "
                f"{_med_p90(b['distance_cm'], b['distance_p90_cm'], 2, '')} | "
                f"{_med_p90(b['bearing_deg'], b['bearing_p90_deg'], 2, '')} | "
                f"{_med_p90(b['yaw_deg'], b['yaw_p90_deg'], 1, '')} | "
                f"{b['false_detections']}/{b['not_visible_frames']} |")
    return "\n".join(lines) + "\n"


def plot(rows: list[Row] | dict[str, list[Row]], path: Path, title: str, max_range: float = 1.0) -> None:
    """Error against range (Figure 5): a scatter per frame and the median per 10 cm, one colour per
    mode when ``rows`` is a dict of several; the last panel is each mode's detection rate
    (tools/eval/plots.py's ``error_vs_range`` on the rows where the mode's rule says visible)."""
    by_mode = rows if isinstance(rows, dict) else {"": rows}

    def arrays(mode_rows: list[Row]) -> dict[str, np.ndarray]:
        visible = [r for r in mode_rows if r.visible]

        def err(attr: str) -> np.ndarray:
            return np.array([np.nan if getattr(r, attr) is None else getattr(r, attr) for r in visible], float)

        return {"range": np.array([r.distance_m for r in visible], float),
                "found": np.array([r.found for r in visible], bool),
                "distance_error_m": err("distance_error_m"), "bearing_error_deg": err("bearing_error_deg"),
                "yaw_error_deg": err("yaw_error_deg")}

    error_vs_range({name: arrays(mode_rows) for name, mode_rows in by_mode.items()}, path, title, max_range,
                   goals=GOALS)


def mode_list(text: str) -> list[str]:
    """``aruco,dolo`` -> ["aruco", "dolo"]; an unknown or repeated name is an argparse error."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in modes.MODES]
    if not names or unknown or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(
            f"{text!r}: give one or more of {', '.join(sorted(modes.MODES))}, comma-separated, each once")
    return names


def setups_for(names: list[str], params: dict, args: argparse.Namespace) -> dict[str, tuple[modes.Mode, dict]]:
    """Each named mode with its group (its options from the command line applied). An option of
    a mode not named is an error; options of the named modes go to their own mode."""
    out = {}
    for name in names:
        table = {k: m for k, m in modes.MODES.items() if k == name or k not in names}
        out[name] = (modes.MODES[name], modes.mode_params(name, params, args, table))
    return out


def add_mode_arguments(parser: argparse.ArgumentParser, flag: str = "--mode") -> None:
    parser.add_argument(flag, type=mode_list, default=["aruco"], metavar="MODES",
                        help=f"tracker modes to measure on the same frames, comma-separated "
                             f"({', '.join(sorted(modes.MODES))}; default aruco)")
    params_mod.add_param_args(parser)
    modes.add_arguments(parser)


def speeds_for(setups: dict[str, tuple[modes.Mode, dict]], frames, no_timing: bool) -> dict[str, list]:
    return {name: [(label, float("nan") if no_timing else time_frames(frames, mode, dict(group, **overrides)))
                   for label, overrides in TIMING.get(name, [("as configured", {})])]
            for name, (mode, group) in setups.items()}


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("recordings", nargs="+", type=Path)
    parser.add_argument("--max-range", type=float, default=1.0, help="acceptance range, metres")
    parser.add_argument("--plot", type=Path, default=None, help="write the error-vs-range PNG here")
    parser.add_argument("--markdown", type=Path, default=None, help="write the results table here")
    parser.add_argument("--json", type=Path, default=None, help="write the summary as JSON here")
    parser.add_argument("--no-timing", action="store_true")
    add_mode_arguments(parser)
    args = parser.parse_args(argv)
    try:
        setups = setups_for(args.mode, params_mod.load_params(DEFAULTS, args.params, args.set), args)
    except ValueError as err:
        parser.error(str(err))

    rows_by_mode, frames = evaluate_modes(args.recordings, setups)
    if not frames:
        print("no frames with ground truth in those recordings", file=sys.stderr)
        return 2
    speeds = speeds_for(setups, frames, args.no_timing)
    summaries = {}
    for name, rows in rows_by_mode.items():
        unseen = [r for r in rows if not r.visible]
        summaries[name] = {
            "within": summarize(rows, 0.0, args.max_range),
            "beyond": summarize(rows, args.max_range, math.inf),
            "bands": [summarize(rows, lo, hi) for lo, hi in zip(RANGE_EDGES_M[:-1], RANGE_EDGES_M[1:])],
            "false_positives": sum(r.found for r in unseen), "not_visible": len(unseen),
            "visible_by": visible_by(name), "mode": name, "timing_ms": dict(speeds[name]),
        }
    if len(setups) == 1:
        (name, (mode, group)), = setups.items()
        s, rows = summaries[name], rows_by_mode[name]
        frame_size = (frames[0][0].shape[1], frames[0][0].shape[0])
        table = markdown(s["within"], s["bands"], s["false_positives"], s["not_visible"],
                         _speed_rows(speeds[name], frame_size, Threads.from_params(group.get("threads")).opencv),
                         len(rows), sorted({r.recording for r in rows}))
        title = TITLES.get(name, f"{name} tracker vs sim ground truth")
    else:
        table = compare_markdown(rows_by_mode, speeds, {n: g for n, (_, g) in setups.items()}, args.max_range)
        title = f"{' and '.join(setups)} against sim ground truth, on the same frames"
    print(table)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(table)
    if args.plot:
        plot(rows_by_mode if len(setups) > 1 else rows_by_mode[args.mode[0]], args.plot, title, args.max_range)
        print(f"plot: {args.plot}")
    if args.json:
        def doc(name: str) -> dict:
            s = summaries[name]
            return {"within": s["within"], "bands": s["bands"], "false_positives": s["false_positives"],
                    "mode": name, "timing_ms": s["timing_ms"], "beyond": s["beyond"], "visible_by": s["visible_by"],
                    "rows": [asdict(r) for r in rows_by_mode[name]]}
        out = doc(args.mode[0]) if len(setups) == 1 else {"modes": {n: doc(n) for n in setups}}
        args.json.write_text(json.dumps(out, indent=1))

    def ok(s: dict) -> bool:  # the hard bound: within 1 m
        w = s["within"]
        return (w["detection_rate"] is not None and w["detection_rate"] >= GOALS["detection_rate"]
                and (w["distance_cm"] or math.inf) <= 100.0)
    return 0 if all(ok(s) for s in summaries.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
