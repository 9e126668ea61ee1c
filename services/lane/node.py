"""The lane service: camera frames in, one LaneEstimate per frame out.

    python -m services.lane [--params FILE] [--set fit.gate_m=0.04] [bus args]

``FrameLane`` turns messages into LaneEstimates with no bus (tests drive it
directly); ``run`` only moves messages between it and Zenoh. Frames arrive
latest-only, so a slow detector skips frames rather than falling behind.
It hears our own commands (planner.cmd) too: dead-reckoned, they move the
markings remembered from earlier frames (memory.py). With no planner on the
bus, each frame is fitted alone.
"""

from __future__ import annotations

import argparse
import logging
import time
from typing import Optional

import cv2

from services.lane.detector import DEFAULTS, Detection, LaneDetector
from shared import keys, schema
from shared import params as params_mod
from shared.bus import Node, add_bus_args, serve_camera, setup_logging
from shared.camera import Camera
from shared.ego_motion import EgoMotion, EgoMotionParams
from shared.images import FrameError, to_bgr


def to_estimate(det: Detection, image: schema.Image, ms: float) -> schema.LaneEstimate:
    pose = det.pose
    stop = det.stop_line
    return schema.LaneEstimate(
        seq=image.seq, stamp=image.stamp, valid=pose.valid, status=pose.status,
        lateral_offset_m=pose.lateral_m if pose.valid else 0.0,
        heading_rad=pose.heading_rad if pose.valid else 0.0,
        confidence=min(max(pose.confidence, 0.0), 1.0) if pose.valid else 0.0,
        curvature_per_m=pose.curvature if pose.valid else 0.0,
        curvature_ahead_per_m=pose.curvature_ahead if pose.valid else 0.0,
        curvature_change_m=pose.change_ahead_m if pose.valid else 0.0,
        stop_line_distance_m=stop.distance_m if stop else None,
        stop_line_length_px=stop.length_px if stop else 0.0,
        yellow_segments=len(det.yellow_segments), white_segments=len(det.white_segments),
        red_segments=len(det.red_segments), remembered_points=pose.remembered_points, processing_ms=ms,
    )


class FrameLane:
    """Messages to LaneEstimates: keeps the camera model and the detector."""

    def __init__(self, params: dict, log: Optional[logging.Logger] = None, clock=time.time):
        self.detector = LaneDetector(params)
        self.camera: Optional[Camera] = None
        self.log = log or logging.getLogger("duckiefollow.lane")
        self._warned: set[str] = set()
        # The lane's ground points are in the axle's frame, so the motion is the axle's.
        self.ego = EgoMotion(EgoMotionParams(camera_forward_m=0.0))
        self._clock = clock  # wall time, for the age of the last command

    def on_camera_info(self, info: schema.CameraInfo) -> None:
        self.camera = Camera.from_info(info)

    def on_command(self, command: schema.Command) -> None:
        """A command on planner.cmd: what our wheels do next, for the marking memory."""
        self.ego.on_command(command.linear_mps, command.angular_radps, self._clock())

    def on_image(self, image: schema.Image) -> schema.LaneEstimate:
        start = time.perf_counter()
        # Every frame steps the dead reckoning, used or not, so the next frame's motion starts from this one.
        motion = self.ego.step(image.stamp, self._clock())
        if self.camera is None:
            return self._nothing(image, "no_camera_info", start,
                                 "no CameraInfo yet: publishing valid=false until it comes")
        try:
            bgr = to_bgr(image)
        except (FrameError, ValueError) as err:
            return self._nothing(image, "bad_frame", start, f"{err} (further bad frames are not logged)")
        det = self.detector.detect(bgr, self.camera, motion)
        return to_estimate(det, image, (time.perf_counter() - start) * 1000.0)

    def _nothing(self, image, status, start, warning) -> schema.LaneEstimate:
        if status not in self._warned:
            self._warned.add(status)
            self.log.warning(warning)
        return schema.LaneEstimate(seq=image.seq, stamp=image.stamp, valid=False, status=status,
                                   processing_ms=(time.perf_counter() - start) * 1000.0)


def run(node: Node, lane: FrameLane) -> None:
    out = node.publisher(keys.LANE)
    node.log.info("lane detector up: %s -> %s", keys.CAMERA_IMAGE.key(node.robot), out.key)
    serve_camera(node, lane.on_camera_info, lane.on_image, out, also={keys.PLANNER_CMD: lane.on_command})


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.lane", description="Lane detector service")
    add_bus_args(parser)
    params_mod.add_param_args(parser)
    parser.add_argument("-v", "--verbose", action="store_true")
    args = parser.parse_args(argv)
    log = setup_logging("lane", args.verbose)
    cv2.setNumThreads(1)  # one frame at a time; leave the other cores to the sim and trackers
    params = params_mod.load_params(DEFAULTS, args.params, args.set)
    with Node("lane", args) as node:
        run(node, FrameLane(params, log))
    return 0
