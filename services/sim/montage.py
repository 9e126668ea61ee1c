"""A picture of the run for a person: top-down view over the follower's camera, one column per moment.

The sim takes a column at the start and at each event of the summary (the follower leaving an
intersection, a collision or off-road onset), captioned from the event's data, and writes them side
by side as one PNG on exit (``--montage FILE``). Top-down: the leader's route (blue), the follower
(green dot) and the leader (red dot), from services.sim.figures.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from services.sim.summary import IntersectionLeft, SummaryEvent

COL_W, COL_H = 320, 240  # each view in a column
MAX_COLUMNS = 8
ONSET_WORDS = {"collision": "COLLISION", "off_road": "OFF ROAD"}  # as the summary's lines say them


class Montage:
    def __init__(self, path: str):
        self.path = Path(path)
        self.columns: list[np.ndarray] = []

    def add(self, world, camera_rgb: np.ndarray, label: str) -> None:
        from services.sim.figures import top_down  # GL render; only when a montage is asked for

        if len(self.columns) >= MAX_COLUMNS:
            self.columns.pop(1)  # keep the start and the latest moments
        top = top_down(world)
        for pose, colour in ((world.truth().follower, (0, 200, 0)), (world.truth().leader, (0, 0, 255))):
            cv2.circle(top, _px(world, pose.x, pose.y), 9, colour, -1, cv2.LINE_AA)
        top = cv2.resize(top, (COL_W, COL_H), interpolation=cv2.INTER_AREA)
        cam = cv2.resize(cv2.cvtColor(camera_rgb, cv2.COLOR_RGB2BGR), (COL_W, COL_H), interpolation=cv2.INTER_AREA)
        col = np.vstack((top, cam))
        cv2.rectangle(col, (0, 0), (COL_W - 1, 22), (0, 0, 0), -1)
        cv2.putText(col, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
        self.columns.append(col)

    def write(self) -> Path | None:
        if not self.columns:
            return None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(self.path), np.hstack(self.columns))
        return self.path


def caption(event: Optional[SummaryEvent], truth) -> str:
    """A column's label: the moment (the start when there is no event), sim time and gap."""
    if event is None:
        moment = "start"
    elif isinstance(event, IntersectionLeft):
        moment = f"#{event.index} {event.follower_turn}"
    else:
        moment = f"{ONSET_WORDS[event.kind]} {event.index}"
    return f"{moment}  t {truth.stamp:.0f} s  gap {truth.leader_distance_m:.2f} m"


def _px(world, x: float, y: float) -> tuple[int, int]:
    """World metres to the top-down image's pixels (the mapping figures.top_down uses)."""
    from services.sim.figures import WINDOW_H, WINDOW_W

    sim = world.sim
    a, b = sim.grid_width * sim.road_tile_size / 2, sim.grid_height * sim.road_tile_size / 2
    scale = (WINDOW_H / 2) / (max(a, b) + 0.1)
    return int(round(WINDOW_W / 2 + (x - a) * scale)), int(round(WINDOW_H / 2 + (-y - b) * scale))
