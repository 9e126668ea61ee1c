"""What `duckiefollow view` draws on a frame, without the bus: ``FrameJoin`` brings one frame's
messages together, ``render`` draws them on its image with a text panel below, ``contact_sheet``
tiles a few pictures. tools/view.py draws a running pipeline with these and tools/eval/clip.py a
recorded episode's worst moment, which must not need Zenoh.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Optional

import cv2
import numpy as np

from shared import schema
from shared.images import to_bgr

PANEL_H = 88
GREEN, RED, WHITE, YELLOW, CYAN = (80, 220, 80), (60, 60, 255), (255, 255, 255), (0, 220, 255), (255, 220, 0)
ORANGE, GREY = (0, 140, 255), (170, 170, 170)


class FrameJoin:
    """Messages of one frame seq brought together; a frame is complete when the planner answered it."""

    def __init__(self, keep: int = 32):
        self.keep = keep
        self.frames: OrderedDict[int, dict] = OrderedDict()
        self.state: Optional[schema.PlannerState] = None  # published on change, so the latest holds

    def add(self, msg: schema.Message) -> Optional[dict]:
        if isinstance(msg, schema.PlannerState):
            self.state = msg
            return None
        entry = self.frames.setdefault(msg.seq, {"targets": {}, "sightings": {}})
        if isinstance(msg, schema.Target):
            entry["targets"][msg.tracker] = msg
        elif isinstance(msg, schema.Sightings):
            entry["sightings"][msg.tracker] = msg
        else:
            entry[type(msg).__name__] = msg
        while len(self.frames) > self.keep:
            self.frames.popitem(last=False)
        if isinstance(msg, schema.Command) and "Image" in entry:
            return self.frames.pop(msg.seq)
        return None


def _text(img, text, org, colour=WHITE, scale=0.45):
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def render(entry: dict, state: Optional[schema.PlannerState]) -> np.ndarray:
    image: schema.Image = entry["Image"]
    frame = to_bgr(image).copy()
    h, w = frame.shape[:2]
    # What detectors saw besides the leader: duckies (obstacles) in orange, other duckiebots in grey.
    for sightings in entry.get("sightings", {}).values():
        for seen in sightings.objects:
            if seen.is_leader:
                continue
            b = seen.box
            colour = ORANGE if seen.label == "duckie" else GREY
            cv2.rectangle(frame, (int(b.x0), int(b.y0)), (int(b.x1), int(b.y1)), colour, 1, cv2.LINE_AA)
            _text(frame, f"{seen.label} {seen.distance_m:.2f} m", (int(b.x0), max(12, int(b.y0) - 4)), colour, 0.4)
    for target in entry["targets"].values():
        if not target.found:
            continue
        if target.corners:
            pts = np.round(np.array(target.corners)).astype(np.int32)
            cv2.polylines(frame, [pts], True, GREEN, 2, cv2.LINE_AA)
            x, y = pts[:, 0].min(), pts[:, 1].min() - 6
        elif target.box is not None:  # a detector's box (DOLO)
            b = target.box
            cv2.rectangle(frame, (int(b.x0), int(b.y0)), (int(b.x1), int(b.y1)), CYAN, 2, cv2.LINE_AA)
            x, y = b.x0, b.y0 - 6
        else:
            continue
        label = f"{target.tracker} {target.distance_m:.2f} m {math.degrees(target.bearing_rad):+.0f}deg"
        _text(frame, label, (int(x), max(12, int(y))), GREEN if target.corners else CYAN)
    panel = np.zeros((PANEL_H, w, 3), np.uint8)
    cmd: schema.Command = entry["Command"]
    line1 = (f"seq {image.seq}  t={image.stamp:6.1f}s   "
             f"cmd v={cmd.linear_mps:+.2f} m/s  w={cmd.angular_radps:+.2f} rad/s")
    _text(panel, line1, (8, 18))
    if state is not None:
        queue = ",".join(state.queue) or "-"
        gap = f"{state.gap_m:.2f}" if state.gap_m is not None else "?"
        colour = RED if state.state == "STOPPED" else CYAN
        _text(panel, f"{state.state} {state.reason}  queue [{queue}]  tracker {state.tracker or '-'}  gap {gap} m"
                     f"  intersections {state.intersections_done}", (8, 40), colour)
    lane: Optional[schema.LaneEstimate] = entry.get("LaneEstimate")
    if lane is not None:
        stop = f"  stop line {lane.stop_line_distance_m:.2f} m" if lane.stop_line_distance_m is not None else ""
        lane_text = (f"lane {lane.status} e={100 * lane.lateral_offset_m:+.1f} cm "
                     f"phi={math.degrees(lane.heading_rad):+.1f}deg{stop}") if lane.valid else f"lane: {lane.status}"
        _text(panel, lane_text, (8, 62), YELLOW)
    truth: Optional[schema.GroundTruth] = entry.get("GroundTruth")
    if truth is not None:
        flags = (" COLLISION" if truth.collision else "") + (" OFF ROAD" if truth.off_road else "")
        _text(panel, f"truth: gap {truth.leader_distance_m:.2f} m  tile {truth.tile_kind}{flags}", (8, 82),
              RED if flags else (180, 180, 180))
    return np.vstack([frame, panel])


def contact_sheet(frames: list[np.ndarray], columns: int = 3, scale: float = 0.75) -> np.ndarray:
    size = (int(frames[0].shape[1] * scale), int(frames[0].shape[0] * scale))
    small = [cv2.resize(f, size, interpolation=cv2.INTER_AREA) for f in frames]
    blank = np.zeros_like(small[0])
    while len(small) % columns:
        small.append(blank)
    rows = [np.hstack(small[i:i + columns]) for i in range(0, len(small), columns)]
    return np.vstack(rows)
