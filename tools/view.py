"""`duckiefollow view`: watch a running pipeline as a video and a contact sheet.

    duckiefollow view -o runs/demo            # until Ctrl-C or the sim's episode ends

Writes `<out>.mp4` (the follower's camera with what each service made of that
frame: each tracker's marker or box and gap, the duckies and other robots a
detector saw, the lane estimate, the planner's state and queue, and the ground
truth beside them) and `<out>.png`, a sheet of frames
sampled along the run, for a look without a video player. It only listens: it
never slows the pipeline (images are latest-only; a frame it could not keep up
with is skipped).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import cv2
import numpy as np

from shared import bus, keys, schema
from shared.images import FrameError
from tools.frames_draw import FrameJoin, contact_sheet, render

SHEET_FRAMES = 12


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="duckiefollow view", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", default="runs/view", help="output path without extension")
    parser.add_argument("--fps", type=float, default=15.0, help="video frame rate")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    bus.add_bus_args(parser)
    args = parser.parse_args(argv)
    log = bus.setup_logging("view")
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    join = FrameJoin()
    writer = None
    kept: list[np.ndarray] = []  # every 20th rendered frame, thinned to SHEET_FRAMES at the end
    rendered = 0
    with bus.Node("view", args) as node:
        for topic in (keys.CAMERA_IMAGE, keys.LANE, keys.PLANNER_CMD, keys.PLANNER_STATE):
            node.subscribe(topic)
        node.subscribe(keys.TRACKER_TARGET, tracker="*")
        node.subscribe(keys.TRACKER_OBJECTS, tracker="*")
        node.subscribe(keys.SIM_TRUTH)
        node.subscribe(keys.SIM_EPISODE)
        started = time.monotonic()
        for event in node.events(timeout=0.5):
            if args.duration is not None and time.monotonic() - started > args.duration:
                break
            if event is None:
                continue
            if isinstance(event.msg, schema.EpisodeEvent):
                if event.msg.kind == "done" and rendered:
                    log.info("episode done: %s", event.msg.detail)
                    break
                continue
            entry = join.add(event.msg)
            if entry is None:
                continue
            try:
                picture = render(entry, join.state)
            except FrameError as err:
                log.warning("skipped a frame: %s", err)
                continue
            if writer is None:
                writer = cv2.VideoWriter(str(out.with_suffix(".mp4")), cv2.VideoWriter_fourcc(*"mp4v"), args.fps,
                                         (picture.shape[1], picture.shape[0]))
            writer.write(picture)
            if rendered % 20 == 0:
                kept.append(picture)
            rendered += 1
    if writer is not None:
        writer.release()
    if not kept:
        log.error("no complete frame seen (is the pipeline running, with a planner answering frames?)")
        return 1
    step = max(1, math.ceil(len(kept) / SHEET_FRAMES))
    cv2.imwrite(str(out.with_suffix(".png")), contact_sheet(kept[::step][:SHEET_FRAMES]))
    log.info("wrote %s (%d frames) and %s", out.with_suffix(".mp4"), rendered, out.with_suffix(".png"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
