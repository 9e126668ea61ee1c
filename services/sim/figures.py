"""README figures: a follower camera frame with the leader and its marker, and
a top-down view of a route. ``.venv-sim/bin/python -m services.sim.figures [OUTDIR]``."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from services.sim.autopilot import AutopilotConfig
from services.sim.world import EpisodeConfig, World, WorldConfig

WINDOW_W, WINDOW_H = 800, 600  # gym-duckietown's top-down render size


def top_down(world: World) -> np.ndarray:
    """Top-down BGR view with the route drawn on the lane (blue), leader (red dot) and follower (green)."""
    sim = world.sim
    # render("top_down") hands back its window-blit copy, flipped upside down: flip it back.
    img = cv2.cvtColor(np.ascontiguousarray(sim.render(mode="top_down")[::-1]), cv2.COLOR_RGB2BGR)
    # The top-down camera looks straight down at the map centre from a height
    # that fits the larger half-extent plus 0.1 m into the vertical field of view.
    a, b = sim.grid_width * sim.road_tile_size / 2, sim.grid_height * sim.road_tile_size / 2
    half = max(a, b) + 0.1
    scale = (WINDOW_H / 2) / half  # px per metre

    def px(xy):
        return int(round(WINDOW_W / 2 + (xy[0] - a) * scale)), int(round(WINDOW_H / 2 + (-xy[1] - b) * scale))

    pts = [px(world.path.at(s).point) for s in np.arange(0.0, world.path.length, 0.03)]
    cv2.polylines(img, [np.array(pts, np.int32)], False, (255, 120, 0), 3, cv2.LINE_AA)
    for entry, seg in world.path.entries():
        cv2.circle(img, px(world.path.at(entry).point), 6, (0, 0, 255), -1, cv2.LINE_AA)
    cv2.circle(img, pts[0], 8, (0, 200, 0), -1, cv2.LINE_AA)
    cv2.putText(img, f"{world.sim.map_name}  route {''.join(t[0] for t in world.path.turns)}", (10, 25),
                cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2, cv2.LINE_AA)
    return img


def main(argv=None) -> int:
    out = Path((argv or sys.argv[1:] or ["docs"])[0])
    out.mkdir(parents=True, exist_ok=True)
    world = World(WorldConfig(autopilot=AutopilotConfig(gap_m=0.35)),
                  EpisodeConfig(map_name="ETH_large_intersect", seed=4, route="random:5", gap_m=0.35))
    cv2.imwrite(str(out / "sim_route_topdown.png"), top_down(world))
    # Drive to a frame where the marker is in view, close, and the leader is in a turn.
    best = None
    for _ in range(900):
        gt = world.truth()
        if gt.marker_visible and 0.3 < gt.leader_distance_m < 0.5 and abs(gt.leader_yaw_rad) > 0.2:
            best = world.render()
            break
        world.step(*world.autopilot_command())
    if best is None:
        best = world.render()
    cv2.imwrite(str(out / "sim_camera.png"), cv2.cvtColor(best, cv2.COLOR_RGB2BGR))
    print(f"wrote {out / 'sim_camera.png'} and {out / 'sim_route_topdown.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
