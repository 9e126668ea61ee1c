"""The whole pipeline in the realtime clock: does every tracker keep up with a 30 frames/s camera?

    .venv/bin/python benchmarks/realtime_trackers.py [--seconds 60] [--services sim,lane,aruco,dolo,planner]

Starts the pipeline as `duckiefollow up` does (tools/pipeline.py: router, sim in the realtime clock at
its 30 frames/s, lane, both trackers, planner; each a process) on ETH_small_intersect and taps the bus
for ``--seconds`` after a warm-up: every camera frame, every Target of every tracker, every Command.
Per tracker it prints the share of camera frames it answered (a Target with that frame's seq; the
images are latest-only, so a tracker that falls behind skips frames rather than queueing them), its
own processing time (Target.processing_ms: decode to estimate) p50 and p95, and the latency from the
frame leaving the sim to its Target leaving the tracker (wall clocks of one machine) p50 and p95;
the same for the lane estimates and the planner's commands. Results depend on the machine's load:
run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from shared import keys, schema  # noqa: E402
from shared.bus import Node  # noqa: E402
from tools.pipeline import Pipeline  # noqa: E402

GOAL_ANSWERED = 0.90  # the issue's: DOLO answers at least 90 % of frames


class Tap:
    """What flows on the bus, per source: seqs answered, processing times, latency."""

    def __init__(self, node: Node):
        self.lock = threading.Lock()
        self.recording = False
        self.frames: dict[int, float] = {}  # seq -> the image's wall_time
        self.answers: dict[str, dict[int, tuple[float, float]]] = {}  # source -> seq -> (wall_time, processing)
        node.subscribe_raw(keys.CAMERA_IMAGE.key(node.robot), self._on(keys.CAMERA_IMAGE, "camera"))
        node.subscribe_raw(keys.LANE.key(node.robot), self._on(keys.LANE, "lane"))
        node.subscribe_raw(keys.TRACKER_TARGET.key(node.robot, "*"), self._on(keys.TRACKER_TARGET, None))
        node.subscribe_raw(keys.PLANNER_CMD.key(node.robot), self._on(keys.PLANNER_CMD, "planner"))

    def _on(self, topic: keys.Topic, source):
        def callback(sample) -> None:
            if not self.recording:
                return
            key = str(sample.key_expr)
            try:
                msg = schema.decode(bytes(sample.payload), topic.type, key)
            except schema.SchemaError:
                return
            with self.lock:
                if source == "camera":
                    self.frames[msg.seq] = msg.wall_time
                    return
                name = source or f"tracker/{keys.tracker_name_of(key)}"
                processing = getattr(msg, "processing_ms", float("nan"))
                self.answers.setdefault(name, {})[msg.seq] = (msg.wall_time, processing)
        return callback

    def report(self) -> list[dict]:
        with self.lock:
            frames = dict(self.frames)
            answers = {k: dict(v) for k, v in self.answers.items()}
        if not frames:
            return []
        lo, hi = min(frames), max(frames)
        # The last half second of frames may still be on their way through the pipeline.
        counted = [s for s in frames if s <= hi - 15]
        rows = []
        for name in sorted(answers):
            got = answers[name]
            answered = [s for s in counted if s in got]
            latency = [(got[s][0] - frames[s]) * 1000.0 for s in answered]
            processing = [got[s][1] for s in answered if got[s][1] == got[s][1]]
            rows.append({
                "source": name, "frames": len(counted), "answered": len(answered),
                "share": len(answered) / max(1, len(counted)),
                "processing_p50_ms": float(np.percentile(processing, 50)) if processing else None,
                "processing_p95_ms": float(np.percentile(processing, 95)) if processing else None,
                "latency_p50_ms": float(np.percentile(latency, 50)) if latency else None,
                "latency_p95_ms": float(np.percentile(latency, 95)) if latency else None,
            })
        span = (frames[hi] - frames[lo]) if hi > lo else 0.0
        rows.insert(0, {"source": "camera", "frames": len(frames),
                        "fps": (len(frames) - 1) / span if span > 0 else None})
        return rows


def fmt(value, digits: int = 1) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def markdown(rows: list[dict], seconds: float, services: str) -> str:
    camera = rows[0]
    lines = [f"Realtime clock, {seconds:.0f} s measured, services {services}; camera "
             f"{fmt(camera.get('fps'))} frames/s on the bus ({camera['frames']} frames).", "",
             "| stage | frames answered | processing p50 / p95 (ms) | frame to answer p50 / p95 (ms) |",
             "|---|---|---|---|"]
    for r in rows[1:]:
        lines.append(f"| {r['source']} | {r['answered']}/{r['frames']} = {r['share']:.1%} "
                     f"| {fmt(r['processing_p50_ms'])} / {fmt(r['processing_p95_ms'])} "
                     f"| {fmt(r['latency_p50_ms'])} / {fmt(r['latency_p95_ms'])} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=60.0, help="how long to measure, after the warm-up")
    p.add_argument("--warmup", type=float, default=10.0, help="seconds after every node is up, not counted")
    p.add_argument("--services", default="sim,lane,aruco,dolo,planner")
    p.add_argument("--map", default="ETH_small_intersect")
    p.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = p.parse_args(argv)

    logs = Path(tempfile.mkdtemp(prefix="realtime_trackers_"))
    with Pipeline(log_dir=logs) as pipe, Node("bench-realtime", pipe.bus_args(), handle_signals=False) as node:
        tap = Tap(node)
        sim_args = ["--map", args.map, "--seed", "0", "--clock", "realtime", "--route", "random:40",
                    "--no-exit-on-done"]
        pipe.start_services(args.services, extra={"sim": sim_args})
        pipe.wait_alive(timeout=120.0)
        time.sleep(args.warmup)
        tap.recording = True
        deadline = time.monotonic() + args.seconds
        while time.monotonic() < deadline:
            time.sleep(1.0)
            dead = [n for n, c in pipe.children.items() if not c.alive()]
            if dead:
                print(f"died: {dead}; logs in {logs}", file=sys.stderr)
                return 2
        tap.recording = False
    rows = tap.report()
    if not rows:
        print(f"no camera frames seen; logs in {logs}", file=sys.stderr)
        return 2
    print(markdown(rows, args.seconds, args.services))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    dolo = next((r for r in rows if r["source"] == "tracker/dolo"), None)
    if dolo is not None:
        met = dolo["share"] >= GOAL_ANSWERED
        verdict = "met" if met else "NOT met"
        print(f"DOLO answered {dolo['share']:.1%} of frames (goal >= {GOAL_ANSWERED:.0%}: {verdict}); "
              f"processing p95 {fmt(dolo['processing_p95_ms'])} ms")
        return 0 if met else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
