"""The tracker service: camera in, one Target per frame out, whatever the mode.

    python -m services.tracker aruco --name aruco --marker-id 0 --marker-size 0.05
    python -m services.tracker dolo --model models/dolo.onnx

The loop is thin on purpose: ``FrameTracker`` turns messages into Targets with
no bus (tests drive it directly), ``run`` moves messages between it and Zenoh.
A mode that predicts where the leader goes (DOLO's association) also hears our
own commands on planner.cmd, and gets the camera's motion since the last frame
from them (ego_motion.py).
The node is named ``tracker/<name>``, so its liveliness token is
``duckiefollow/alive/<robot>/tracker/<name>``, which the planner watches to tell
"nothing seen" (found=false) from "tracker gone" (token dropped).
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path
from typing import Optional

from services.tracker import modes
from services.tracker.estimator import Estimator
from shared import keys, schema
from shared import params as params_mod
from shared.bus import Node, add_bus_args, serve_camera, setup_logging
from shared.camera import Camera
from shared.ego_motion import EgoMotion
from shared.images import FrameError, to_bgr

DEFAULTS = Path(__file__).with_name("defaults.yaml")


class FrameTracker:
    """Messages to Targets for one tracker: keeps the camera model and the mode."""

    def __init__(self, name: str, estimator: Estimator, log: Optional[logging.Logger] = None,
                 ego: Optional[EgoMotion] = None, clock=time.time):
        self.name, self.estimator = name, estimator
        self.ego = ego  # None: the mode takes no motion
        self._clock = clock  # wall time, for the age of the last command
        self.camera: Optional[Camera] = None
        self.log = log or logging.getLogger(f"duckiefollow.tracker.{name}")
        self._last_seq: Optional[int] = None
        self._warned: set[str] = set()
        # This frame's tracker.objects message, for a mode that detects objects (None otherwise).
        self.sightings: Optional[schema.Sightings] = None

    def on_camera_info(self, info: schema.CameraInfo) -> None:
        self.camera = Camera.from_info(info)
        if self.ego is not None:
            self.ego.set_camera_forward(info.camera_forward_m)

    def on_command(self, command: schema.Command) -> None:
        """A command on planner.cmd: what our wheels are doing next (for the mode's prediction)."""
        if self.ego is not None:
            self.ego.on_command(command.linear_mps, command.angular_radps, self._clock())

    def on_image(self, image: schema.Image) -> schema.Target:
        """The Target for this frame; found=false when nothing usable is seen."""
        start = time.perf_counter()
        self.sightings = None
        if self._last_seq is not None and image.seq < self._last_seq:
            self.estimator.reset()  # the sim restarted: old history would mislead
        self._last_seq = image.seq
        # Every frame steps the dead reckoning, used or not, so the next frame's motion starts from this one.
        motion = self.ego.step(image.stamp, self._clock()) if self.ego is not None else None
        if self.camera is None:
            self._warn_once("no_info", "no CameraInfo yet: publishing found=false until it comes")
            return self._nothing(image, start)
        try:
            bgr = to_bgr(image)
        except FrameError as err:
            self._warn_once("bad_frame", f"{err} (further bad frames are not logged)")
            return self._nothing(image, start)
        estimate = self.estimator.estimate(bgr, self.camera_for(bgr.shape[1], bgr.shape[0]), image.stamp, motion)
        self.sightings = estimate.to_sightings(self.name, image.seq, image.stamp)
        return estimate.to_target(self.name, image.seq, image.stamp, self._ms_since(start))

    def camera_for(self, width: int, height: int) -> Camera:
        """The camera that took a frame of this size: CameraInfo's, rescaled when
        the stream was resized (so every mode gets K in its image's pixels)."""
        return self.camera.scaled_to(width, height)

    def _nothing(self, image: schema.Image, start: float) -> schema.Target:
        return schema.Target(tracker=self.name, found=False, seq=image.seq, stamp=image.stamp,
                             processing_ms=self._ms_since(start))

    @staticmethod
    def _ms_since(start: float) -> float:
        return (time.perf_counter() - start) * 1000.0

    def _warn_once(self, kind: str, text: str) -> None:
        if kind not in self._warned:
            self._warned.add(kind)
            self.log.warning(text)


def build_parser() -> argparse.ArgumentParser:
    # The estimator is a positional word (`services.tracker aruco`) so that the
    # bus flags stay the same in every program, --mode (Zenoh's) included. Each
    # mode adds its own options (modes.py); another mode's option is an error.
    parser = argparse.ArgumentParser(prog="python -m services.tracker", description=__doc__.split("\n")[0])
    add_bus_args(parser)
    names = sorted(modes.MODES)
    parser.add_argument("tracker_mode", nargs="?", choices=names, default="aruco", metavar="MODE",
                        help=f"which estimator: {', '.join(names)} (default aruco)")
    parser.add_argument("--name", default=None,
                        help="tracker name in keys and liveliness (default: the mode); two trackers need two names")
    parser.add_argument("-v", "--verbose", action="store_true")
    params_mod.add_param_args(parser)
    modes.add_arguments(parser)
    return parser


def make_estimator(mode: str, params: dict, args: argparse.Namespace) -> Estimator:
    """Mode ``mode``'s estimator from the loaded parameters and its command-line options."""
    return modes.MODES[mode].build(modes.mode_params(mode, params, args))


def run(args: argparse.Namespace) -> int:
    mode = args.tracker_mode
    name = args.name or mode
    log = setup_logging(f"tracker/{name}", args.verbose)
    params = params_mod.load_params(DEFAULTS, args.params, args.set)
    uses_motion = modes.MODES[mode].uses_motion
    tracker = FrameTracker(name, make_estimator(mode, params, args), log, ego=EgoMotion() if uses_motion else None)
    with Node(f"tracker/{name}", args) as node:
        targets = node.publisher(keys.TRACKER_TARGET, tracker=name)
        objects = node.publisher(keys.TRACKER_OBJECTS, tracker=name) if modes.MODES[mode].detects_objects else None
        log.info("mode %s publishing on %s%s", mode, targets.key, f" and {objects.key}" if objects else "")

        def answer(image: schema.Image) -> schema.Target:
            target = tracker.on_image(image)
            if objects is not None and tracker.sightings is not None:
                objects.put(tracker.sightings)  # before the Target: the planner acts on a frame's Target
            return target

        serve_camera(node, tracker.on_camera_info, answer, targets,
                     also={keys.PLANNER_CMD: tracker.on_command} if uses_motion else None)
        log.info("stopped after %d targets", targets.sent)
    return 0


def main(argv: Optional[list[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        modes.check_options(args.tracker_mode, args)
    except ValueError as err:
        parser.error(str(err))
    return run(args)
