"""Render lane-detector frames with ground truth from the real gym-duckietown sim.

A stop-gap until the sim service and the recording tools exist: it places the
follower at sampled poses on the right-lane curves of each map (lateral offset
and heading perturbed, so the truth is known by construction), renders the
camera and writes JPEG frames plus one JSON line of truth per frame.

    .venv-sim/bin/python benchmarks/capture_lane_frames.py --out runs/lane_frames --per-map 160

Truth conventions are the project's (shared/schema.py): lateral offset positive
to the left of the right-lane centre, heading positive turned left; the stop
line distance is the perpendicular distance from the camera's ground point to
the near edge of the next stop line ahead (None when none within 1.2 m).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
from pathlib import Path

MAPS = ["ETH_large_intersect", "ETH_small_intersect", "loop_dyn_duckiebots", "loop_obstacles",
        "regress_4way_adam", "udem1"]
STOP_LOOKAHEAD_M = 1.2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run as a script: shared/ lives there


def quiet_import():
    """gym_duckietown prints on import and logs DEBUG; keep the capture readable."""
    logging.disable(logging.INFO)
    stdout, sys.stdout = sys.stdout, open(os.devnull, "w")
    try:
        import gym_duckietown.simulator as sim_mod
    finally:
        sys.stdout.close()
        sys.stdout = stdout
    return sim_mod


def camera_info(env, sim_mod) -> dict:
    """The pinhole model the sim's OpenGL camera amounts to (gluPerspective, no distortion)."""
    from shared.camera import intrinsics

    w, h = env.camera_width, env.camera_height
    return dict(width=w, height=h, K=[float(k) for k in intrinsics(w, h, env.cam_fov_y).ravel()], D=[],
                camera_height_m=float(env.cam_height), camera_pitch_rad=math.radians(env.cam_angle[0]),
                camera_forward_m=float(sim_mod.CAMERA_FORWARD_DIST))


def heading_of(vec) -> float:
    # The sim's direction vector is (cos a, 0, -sin a).
    return math.atan2(-vec[2], vec[0])


def stop_line_distance(env, cam_xz, angle) -> float | None:
    """Walk ahead from the camera along the heading; the first boundary crossed
    into an intersection tile is where its stop line's near edge lies."""
    import numpy as np
    ts = env.road_tile_size
    here = env.get_grid_coords(np.array([cam_xz[0], 0, cam_xz[1]]))
    tile = env._get_tile(*here)
    if tile is None or "way" in tile["kind"]:
        return None
    d = np.array([math.cos(angle), -math.sin(angle)])
    prev = here
    for step in np.arange(0.005, STOP_LOOKAHEAD_M, 0.005):
        p = np.asarray(cam_xz) + step * d
        ij = env.get_grid_coords(np.array([p[0], 0, p[1]]))
        if ij != prev:
            t = env._get_tile(*ij)
            if t is None or not t["drivable"]:
                return None
            if "way" in t["kind"]:
                # Perpendicular distance from the camera to the shared tile edge.
                if ij[0] != prev[0]:
                    edge_x = max(ij[0], prev[0]) * ts
                    return abs(edge_x - cam_xz[0])
                edge_z = max(ij[1], prev[1]) * ts
                return abs(edge_z - cam_xz[1])
            prev = ij
    return None


def sample_poses(env, sim_mod, rng, n, off_road_share=0.08, wrong_way_share=0.0):
    import numpy as np
    drivable = [t for t in env.grid if t["drivable"]]
    non_drivable = [t for t in env.grid if not t["drivable"]]
    ts = env.road_tile_size
    out = []
    tries = 0
    while len(out) < n and tries < n * 50:
        tries += 1
        if non_drivable and rng.random() < off_road_share:
            t = non_drivable[rng.integers(len(non_drivable))]
            i, j = t["coords"]
            pos = np.array([(i + rng.uniform(0.2, 0.8)) * ts, 0.0, (j + rng.uniform(0.2, 0.8)) * ts])
            angle = rng.uniform(-math.pi, math.pi)
            out.append(dict(pos=pos, angle=angle, offset=None, heading=None, kind=t["kind"], on_road=False))
            continue
        # Weight intersections and curves up: they are the hard part and rarer.
        t = drivable[rng.integers(len(drivable))]
        kind = t["kind"]
        if kind.startswith("straight") and rng.random() < 0.35:
            continue
        curves = env._get_tile(*t["coords"])["curves"]
        cps = curves[rng.integers(len(curves))]
        u = rng.uniform(0.05, 0.95)
        point = sim_mod.bezier_point(cps, u)
        tangent = sim_mod.bezier_tangent(cps, u)
        tangent = tangent / np.linalg.norm(tangent)
        left = -np.cross(tangent, np.array([0.0, 1.0, 0.0]))
        offset = float(rng.normal(0.0, 0.035))
        offset = max(-0.07, min(0.07, offset))
        dheading = float(rng.normal(0.0, math.radians(8)))
        dheading = max(-math.radians(20), min(math.radians(20), dheading))
        pos = point + offset * left
        angle = heading_of(tangent) + dheading
        if not env._valid_pose(pos, angle):
            continue
        if rng.random() < wrong_way_share:
            # In the lane but facing against it: the estimate must say so, not give a pose.
            out.append(dict(pos=pos, angle=angle + math.pi, offset=None, heading=None, kind=kind, on_road=True,
                            wrong_way=True))
            continue
        out.append(dict(pos=pos, angle=angle, offset=offset, heading=dheading, kind=kind, on_road=True))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="runs/lane_frames")
    parser.add_argument("--maps", default=",".join(MAPS))
    parser.add_argument("--per-map", type=int, default=160)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--quality", type=int, default=90, help="JPEG quality")
    parser.add_argument("--wrong-way-share", type=float, default=0.0,
                        help="share of poses turned to face against the lane")
    args = parser.parse_args(argv)

    import cv2
    import numpy as np
    sim_mod = quiet_import()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    with open(out / "frames.jsonl", "w") as index:
        for map_name in args.maps.split(","):
            env = sim_mod.Simulator(map_name=map_name, domain_rand=False, draw_curve=False, draw_bbox=False,
                                    camera_width=640, camera_height=480, seed=args.seed, max_steps=10**9)
            env.reset()
            info = camera_info(env, sim_mod)
            poses = sample_poses(env, sim_mod, rng, args.per_map, wrong_way_share=args.wrong_way_share)
            for k, pose in enumerate(poses):
                env.cur_pos, env.cur_angle = pose["pos"], pose["angle"]
                rgb = env.render_obs()
                name = f"{map_name}_{k:04d}.jpg"
                cv2.imwrite(str(out / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                            [cv2.IMWRITE_JPEG_QUALITY, args.quality])
                cam = pose["pos"] + info["camera_forward_m"] * np.array(
                    [math.cos(pose["angle"]), 0.0, -math.sin(pose["angle"])])
                stop = stop_line_distance(env, (cam[0], cam[2]), pose["angle"]) if pose["on_road"] else None
                try:
                    lp = env.get_lane_pos2(pose["pos"], pose["angle"])
                    sim_lane = [float(lp.dist), float(lp.angle_rad)]
                except Exception:
                    sim_lane = None
                index.write(json.dumps(dict(
                    file=name, map=map_name, tile_kind=pose["kind"], on_road=pose["on_road"],
                    wrong_way=pose.get("wrong_way", False),
                    lane_offset_m=pose["offset"], lane_heading_rad=pose["heading"], stop_line_distance_m=stop,
                    sim_lane_pos2=sim_lane, pose=[float(pose["pos"][0]), float(pose["pos"][2]), float(pose["angle"])],
                    camera=info)) + "\n")
            env.close()
            print(f"{map_name}: done", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
