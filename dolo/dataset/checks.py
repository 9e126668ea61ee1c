"""Checks of the generator that need a hand-made scene, run under .venv-sim by
tests/test_dolo_labels.py: ``python -m dolo.dataset.checks CHECK`` prints one JSON line."""

from __future__ import annotations

import json
import math
import sys

import numpy as np


def check_hidden_behind_building(map_name: str = "regress_4way_adam") -> dict:
    """A duckiebot straight behind a building, seen from its other side, and one beside it in clear view."""
    from dolo.dataset import labels as lab
    from dolo.dataset.idrender import IdRenderer
    from dolo.dataset.scenes import Placed, Scene, SceneSampler, set_pose
    from services.sim import simulator as simmod
    from services.sim.route import distance_to_polygon

    sim = simmod.make_simulator(map_name, width=640, height=480, frame_rate=30, seed=0)
    sim.seed(0)
    sim.reset()
    sampler, renderer, cam = SceneSampler(sim), IdRenderer(sim), lab.camera_model(sim)
    building = next(o for o in sim.objects if o.kind == "building")
    centre = np.array([building.pos[0], -building.pos[2]])
    half = np.abs(np.asarray(building.max_coords) * building.scale)[[0, 2]]
    radius = float(np.hypot(*half))
    footprints = [c for _, c in sim.static_footprints()]
    for k in range(16):
        u = np.array([math.cos(k * math.pi / 8), math.sin(k * math.pi / 8)])
        camera = centre + (radius + 0.9) * u
        if min(distance_to_polygon(camera[None], c)[0] for c in footprints) < 0.15:
            continue
        heading = math.atan2(-u[1], -u[0])  # facing the building
        follower = camera - simmod.CAMERA_FORWARD_M * np.array([math.cos(heading), math.sin(heading)])
        scene = Scene("mixed", follower, heading)
        hidden = Placed(sampler.plain_bot("red", 0), "duckiebot")
        set_pose(hidden.obj, centre - (radius + 0.25) * u, heading)
        side = np.array([-u[1], u[0]])
        clear = Placed(sampler.plain_bot("green", 1), "duckiebot")
        set_pose(clear.obj, camera - 0.5 * u + 0.12 * side, heading)
        scene.placed = [hidden, clear]
        sampler.apply(scene)
        objects, _ = lab.label_frame(sim, renderer, scene.placed, cam)
        sampler.clear(scene)
        if len(objects) == 2 and objects[1]["visible_fraction"] > 0.9:
            return {"direction": k, "hidden": objects[0], "clear": objects[1]}
    return {"direction": None}


def main(argv: list[str]) -> int:
    checks = {"hidden_behind_building": check_hidden_behind_building}
    result = checks[argv[0]](*argv[1:])
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
