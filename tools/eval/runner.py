"""One episode of a suite: a pipeline on the launcher API, the bus recorded while it runs.

The runner starts a router of its own (a free loopback port, so episodes can run
side by side), joins it with a recorder before any service starts, then starts
sim, lane, the episode's trackers and the planner from the process table as
`duckiefollow up` does, and waits for the sim to end the episode. Everything the
robot's keys carry is recorded as it came (shared/recording.py, MCAP); camera frames are
optional and subsampled, re-encoded as small JPEGs, because full frames at 30 per
second would be most of the disk and of the recorder's CPU.

The episode folder ends up with episode.json (the spec), recording.mcap,
summary.json (the sim's scorecard and the map's layout), run.json (wall time,
exit codes, what went wrong) and logs/<process>.log.
"""

from __future__ import annotations

import json
import subprocess
import threading
import time
from pathlib import Path
from typing import Callable, Optional

import cv2

from shared import bus, keys, schema
from shared.images import FrameError, to_bgr
from shared.recording import McapRecordingWriter
from tools.eval import episode as episode_files
from tools.eval.suite import lane_arguments, planner_arguments, sim_arguments
from tools.pipeline import Pipeline, PipelineError

RUN_INFO = "run.json"
REPO = Path(__file__).resolve().parents[2]


def code_version(repo: Path = REPO) -> Optional[str]:
    """The commit the services ran from, "+changes" when tracked files differ from it; None outside git."""
    try:
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+changes" if dirty else "")

_running: set[Pipeline] = set()  # pipelines of episodes in progress, so an interrupted eval can stop them
_running_lock = threading.Lock()
_interrupted = threading.Event()  # set once by stop_running: every episode still running ends as interrupted


def stop_running() -> None:
    """Stop every episode's pipeline now (Ctrl-C in the eval); each such episode ends with an error."""
    _interrupted.set()
    with _running_lock:
        pipes = list(_running)
    for pipe in pipes:
        pipe.stop(grace=1.0)


class BusRecorder:
    """Records every topic of one robot (and the sim's) into a recording file while it is open.

    Camera frames: every ``every``-th seq (0: none), resized by ``scale`` and stored as JPEG of ``quality``.
    """

    def __init__(self, bus_args, path: Path, robot: str, frames: dict, meta: Optional[dict] = None):
        self.bus_args, self.path, self.robot = bus_args, Path(path), robot
        self.every = int(frames.get("every", 0) or 0)
        self.scale = float(frames.get("scale", 1.0))
        self.quality = int(frames.get("quality", 80))
        self.meta = meta or {}
        self.lock = threading.Lock()
        self.bad_images = 0
        self._closed = False

    def __enter__(self) -> "BusRecorder":
        self.writer = McapRecordingWriter(self.path, self.meta)
        self.node = bus.Node("eval/recorder", self.bus_args, robot=self.robot, handle_signals=False)
        self.node.__enter__()
        for topic in keys.TOPICS:
            if topic is keys.CAMERA_IMAGE:
                continue
            self.node.subscribe_raw(topic.key(self.robot), self._on_sample)
        if self.every > 0:
            self.node.subscribe_raw(keys.CAMERA_IMAGE.key(self.robot), self._on_image)
        return self

    def _write(self, key: str, payload: bytes) -> None:
        with self.lock:
            if not self._closed:
                self.writer.write(key, payload)

    def _on_sample(self, sample) -> None:
        self._write(str(sample.key_expr), sample.payload.to_bytes())

    def _on_image(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            image = schema.decode(sample.payload.to_bytes(), schema.Image, key)
            if image.seq % self.every:
                return
            bgr = to_bgr(image)
        except (schema.SchemaError, FrameError):
            self.bad_images += 1  # counted and dropped, as any subscriber does; the recording stays readable
            return
        if self.scale != 1.0:
            bgr = cv2.resize(bgr, None, fx=self.scale, fy=self.scale, interpolation=cv2.INTER_AREA)
        ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            self.bad_images += 1
            return
        small = schema.Image(seq=image.seq, stamp=image.stamp, wall_time=image.wall_time, width=bgr.shape[1],
                             height=bgr.shape[0], encoding="jpeg", data=jpeg.tobytes())
        self._write(key, schema.encode(small))

    def __exit__(self, *exc) -> None:
        with self.lock:
            self._closed = True
        self.node.close()
        self.writer.close()


def _no_intersections(folder: Path) -> bool:
    """The sim refused the route because the map's roads have no intersection (then a free route is run)."""
    log = folder / "logs" / "sim.log"
    text = log.read_text(errors="replace") if log.exists() else ""
    return "ERROR" in text and "intersection" in text


def _attempt(spec: dict, folder: Path, route: str, max_frames: int) -> dict:
    summary = folder / episode_files.SUMMARY
    summary.unlink(missing_ok=True)
    started = time.monotonic()
    services = ["sim", "lane", *spec["trackers"], "planner"]
    info: dict = {"route": route, "max_frames": max_frames, "services": services, "code": code_version()}
    try:
        with Pipeline(log_dir=folder / "logs", log=lambda text: None) as pipe:
            with _running_lock:
                _running.add(pipe)
            meta = {"episode": spec, "route": route, "endpoint": pipe.endpoint}
            recording = folder / episode_files.RECORDING
            with BusRecorder(pipe.bus_args(), recording, pipe.robot, spec["frames"], meta) as rec:
                pipe.start_services(services, extra={"sim": sim_arguments(spec, summary, route, max_frames),
                                                     "planner": planner_arguments(spec),
                                                     "lane": lane_arguments(spec)})
                try:
                    info["sim_exit"] = pipe.children["sim"].wait(max(1.0, float(spec["timeout_s"])))
                except subprocess.TimeoutExpired:
                    info["error"] = f"timed out after {spec['timeout_s']:g} s of wall time"
                    info["sim_exit"] = None
                if _interrupted.is_set():  # stopped from outside: not a finished episode, however the sim ended
                    info["error"] = "interrupted before the episode ended: run it again"
                time.sleep(0.3)  # the last Command and state of the final frame arrive
                info["bad_images"] = rec.bad_images
            codes = pipe.stop()
            with _running_lock:
                _running.discard(pipe)
            # The router and services end by SIGTERM (a negative code or 0); anything else died on its own.
            info["exit_codes"] = codes
            died = {name: code for name, code in codes.items()
                    if name != "sim" and code not in (0, -15, -9, None) and not pipe.children[name].overran}
            if died:
                info["died"] = died
    except (PipelineError, FileNotFoundError, OSError) as err:
        info["error"] = f"pipeline: {err}"
    info["wall_s"] = round(time.monotonic() - started, 2)
    if "error" not in info and not summary.exists():
        info["error"] = f"the sim wrote no summary (exit {info.get('sim_exit')}): see {folder / 'logs' / 'sim.log'}"
    return info


def run_episode(spec: dict, folder: Path, log: Callable[[str], None] = print) -> dict:
    """Run one episode into ``folder`` (emptied of an earlier attempt's recording); returns its run info,
    also written to run.json. A failure is reported in ``info["error"]``, never raised."""
    (folder / "logs").mkdir(parents=True, exist_ok=True)
    (folder / episode_files.SPEC).write_text(json.dumps(spec, indent=1))
    for stale in (RUN_INFO, "metrics.json", episode_files.LEGACY_RECORDING):
        (folder / stale).unlink(missing_ok=True)
    info = _attempt(spec, folder, spec["route"], spec["max_frames"])
    if "error" in info and spec["route"] and spec["free_route_fallback"] and _no_intersections(folder):
        log(f"{spec['id']}: {spec['map']} has no intersection on its roads: a free route of "
            f"{spec['free_frames']} frames instead")
        info = _attempt(spec, folder, "", spec["free_frames"])
        info["no_intersections"] = True
    (folder / RUN_INFO).write_text(json.dumps(info, indent=1))
    return info


def read_run_info(folder: Path) -> Optional[dict]:
    path = folder / RUN_INFO
    return json.loads(path.read_text()) if path.exists() else None
