"""The whole pipeline in the realtime clock: does every tracker keep up with a 30 frames/s camera?

    .venv/bin/python benchmarks/realtime_trackers.py [--seconds 60] [--services sim,lane,aruco,dolo,planner]
    .venv/bin/python benchmarks/realtime_trackers.py --frames runs/dolo6/episodes/udem1_s0/recording.mcap

Starts the pipeline as `duckiefollow up` does (tools/pipeline.py: router, sim in the realtime clock at
its 30 frames/s, lane, both trackers, planner; each a process) on ETH_small_intersect and taps the bus
for ``--seconds`` after a warm-up: every camera frame, every Target of every tracker, every Command.
Per tracker it prints the share of camera frames it answered (a Target with that frame's seq; the
images are latest-only, so a tracker that falls behind skips frames rather than queueing them), its
own processing time (Target.processing_ms: decode to estimate) p50 and p95, and the latency from the
frame leaving the sim to its Target leaving the tracker (wall clocks of one machine) p50 and p95;
the same for the lane estimates and the planner's commands. Results depend on the machine's load:
run it on a quiet machine.

``--frames RECORDING``: the camera is the recording's frames instead of the sim, published by this
process at exactly ``--fps`` per wall second (looped, renumbered, stamped now, with the recording's
CameraInfo marked realtime), to lane, both trackers and planner. On a 2-core machine the sim cannot
render 30 frames/s beside the pipeline; this asks whether the perception and planning stages keep up
with a camera that does. The planner's commands then move nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import msgspec
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from shared import keys, schema  # noqa: E402
from shared.bus import Node  # noqa: E402
from shared.recording import RecordingError, read_recording  # noqa: E402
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


def recorded_frames(path: Path, limit: int) -> tuple[list[schema.Image], schema.CameraInfo]:
    """A recording's first ``limit`` camera frames, as the sim sends them (bgr8 at the CameraInfo's size:
    an evaluation records every 10th frame as a half-size JPEG), and its first CameraInfo."""
    recorded: list[schema.Image] = []
    info = None
    for record in read_recording(path):
        topic = keys.topic_for_key(record.key)
        if topic is keys.CAMERA_IMAGE and len(recorded) < limit:
            recorded.append(record.decode())
        elif topic is keys.CAMERA_INFO and info is None:
            info = record.decode()
        if info is not None and len(recorded) >= limit:
            break
    if not recorded or info is None:
        raise RecordingError(f"{path}: no camera frames or no CameraInfo recorded "
                             f"({len(recorded)} frames, CameraInfo {'yes' if info else 'no'})")
    images = []
    for frame in recorded:
        if frame.encoding == "jpeg":
            bgr = cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_COLOR)
        else:
            bgr = np.frombuffer(frame.data, np.uint8).reshape(frame.height, frame.width, 3)
        if bgr.shape[:2] != (info.height, info.width):
            bgr = cv2.resize(bgr, (info.width, info.height), interpolation=cv2.INTER_LINEAR)
        images.append(msgspec.structs.replace(frame, width=info.width, height=info.height, encoding="bgr8",
                                              data=np.ascontiguousarray(bgr).tobytes()))
    return images, info


class RecordedCamera(threading.Thread):
    """The camera, from recorded frames: one every 1/fps wall seconds on a fixed schedule (a late frame
    is sent at once, never made up for), renumbered and stamped as the sim's realtime clock would."""

    def __init__(self, node: Node, images: list[schema.Image], info: schema.CameraInfo, fps: float):
        super().__init__(daemon=True, name="recorded-camera")
        self.images, self.fps = images, fps
        self.info = msgspec.structs.replace(info, lockstep=False)
        self.image_out = node.publisher(keys.CAMERA_IMAGE)
        self.info_out = node.publisher(keys.CAMERA_INFO)
        self.halt = threading.Event()

    def run(self) -> None:
        period, start, seq = 1.0 / self.fps, time.monotonic(), 0
        while not self.halt.is_set():
            stamp = seq * period
            if seq % keys.CAMERA_INFO_EVERY_FRAMES == 0:
                self.info_out.put(msgspec.structs.replace(self.info, seq=seq, stamp=stamp, wall_time=time.time()))
            frame = self.images[seq % len(self.images)]
            self.image_out.put(msgspec.structs.replace(frame, seq=seq, stamp=stamp, wall_time=time.time()))
            seq += 1
            self.halt.wait(max(0.0, start + seq * period - time.monotonic()))


def fmt(value, digits: int = 1) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def markdown(rows: list[dict], seconds: float, services: str, camera_source: str = "the sim") -> str:
    camera = rows[0]
    lines = [f"Realtime clock, {seconds:.0f} s measured, services {services}; camera ({camera_source}) "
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
    p.add_argument("--frames", type=Path, default=None, metavar="RECORDING",
                   help="the camera is this recording's frames at --fps, not the sim (sim left out of --services)")
    p.add_argument("--fps", type=float, default=30.0, help="with --frames: frames per wall second")
    p.add_argument("--frame-limit", type=int, default=300, help="with --frames: frames kept in memory and looped")
    args = p.parse_args(argv)

    services = args.services
    camera = None
    if args.frames is not None:
        if not args.fps > 0:
            p.error(f"--fps must be above 0, got {args.fps}")
        try:
            images, info = recorded_frames(args.frames, args.frame_limit)
        except (OSError, RecordingError, schema.SchemaError) as err:
            print(f"error: --frames: {err}", file=sys.stderr)
            return 2
        services = ",".join(s for s in services.split(",") if s.strip() and s.strip() != "sim")
    logs = Path(tempfile.mkdtemp(prefix="realtime_trackers_"))
    with Pipeline(log_dir=logs) as pipe, Node("bench-realtime", pipe.bus_args(), handle_signals=False) as node:
        tap = Tap(node)
        if args.frames is not None:
            camera = RecordedCamera(node, images, info, args.fps)
            camera.start()  # before the services: they wait for a CameraInfo
        sim_args = ["--map", args.map, "--seed", "0", "--clock", "realtime", "--route", "random:40",
                    "--no-exit-on-done"]
        pipe.start_services(services, extra={"sim": sim_args})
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
        if camera is not None:
            camera.halt.set()
            camera.join(timeout=5.0)
    rows = tap.report()
    if not rows:
        print(f"no camera frames seen; logs in {logs}", file=sys.stderr)
        return 2
    source = "the sim" if args.frames is None else f"{args.frames}, {len(images)} frames looped at {args.fps:g}/s"
    print(markdown(rows, args.seconds, services, source))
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
