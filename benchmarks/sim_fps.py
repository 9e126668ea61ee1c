"""Sim service frames/s in lockstep against an instant-reply command stub, as a
ratio to raw gym-duckietown step+render measured in the same run.

    .venv/bin/python benchmarks/sim_fps.py [--frames 300] [--width 640 --height 480]

Runs a pipeline (tools/pipeline.py: a router on a free port and the sim service
in its own environment) and a stub here that answers every Image with the Command for its seq. The raw
figure is Simulator.step (physics + render + its reward bookkeeping) on the
same map and resolution, in the sim environment, in the same run.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from shared import keys, schema  # noqa: E402
from shared.bus import Node  # noqa: E402
from tools import process_table  # noqa: E402
from tools.pipeline import Pipeline  # noqa: E402

RAW = """
import sys, time, contextlib, io, logging
sys.path.insert(0, {repo!r})
from services.sim import simulator as simmod  # the same quiet import
import numpy as np
sim = simmod.gd.Simulator(map_name={map!r}, camera_width={w}, camera_height={h}, domain_rand=False, seed=0,
                          max_steps=10**9)
if {with_robot}:
    # the same scene as the service: a second duckiebot ahead of the camera
    mesh = simmod.gd.get_duckiebot_mesh("blue")
    pos = sim.cur_pos + 0.6 * simmod.gd.get_dir_vec(sim.cur_angle)
    sim.objects.append(simmod.gd.WorldObj(dict(kind="duckiebot", mesh=mesh, pos=pos, angle=sim.cur_angle, scale=1.0,
                                               optional=False, static=True), False, simmod.gd.SAFETY_RAD_MULT))
for _ in range(10):
    sim.step(np.array([0.1, 0.1]))
t0 = time.perf_counter()
for _ in range({n}):
    sim.step(np.array([0.1, 0.1]))
print({n} / (time.perf_counter() - t0))
"""


def raw_fps(map_name: str, width: int, height: int, frames: int, with_robot: bool) -> float:
    code = RAW.format(repo=str(REPO), map=map_name, w=width, h=height, n=frames, with_robot=with_robot)
    out = subprocess.run([process_table.interpreter("sim"), "-c", code], capture_output=True, text=True, check=True,
                         cwd=REPO)
    return float(out.stdout.strip().splitlines()[-1])


def service_fps(map_name: str, width: int, height: int, frames: int, warmup: int = 15) -> float:
    logs = Path(tempfile.mkdtemp(prefix="sim_fps_"))
    with Pipeline(log_dir=logs) as pipe, Node("bench-stub", pipe.bus_args("follower"), handle_signals=False) as node:
        images = node.subscribe(keys.CAMERA_IMAGE, latest_only=False)
        cmds = node.publisher(keys.PLANNER_CMD)
        pipe.start("sim", ["--map", map_name, "--clock", "lockstep", "--width", str(width), "--height", str(height),
                           "--route", "random:8", "--max-frames", str(frames + warmup + 5), "--lockstep-timeout", "5"])
        t0 = None
        count = 0
        while count < frames + warmup:
            got = images.recv(timeout=60)
            if got is None:
                raise RuntimeError(f"no frame from the sim; see {logs}/sim.log")
            cmds.put(schema.Command(seq=got.msg.seq, stamp=got.msg.stamp, linear_mps=0.15,
                                    angular_radps=0.0, source="bench"))
            count += 1
            if count == warmup:
                t0 = time.perf_counter()
        return frames / (time.perf_counter() - t0)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--map", default="ETH_small_intersect")
    args = p.parse_args()
    size = (args.map, args.width, args.height, args.frames)
    # Before and after the service, so load drift on a shared box evens out.
    same = [raw_fps(*size, with_robot=True)]
    bare = [raw_fps(*size, with_robot=False)]
    svc = service_fps(*size)
    same.append(raw_fps(*size, with_robot=True))
    bare.append(raw_fps(*size, with_robot=False))
    raw_same, raw_bare = sum(same) / 2, sum(bare) / 2
    print(f"raw gym-duckietown Simulator.step (physics + render) at {args.width}x{args.height} on {args.map}:")
    print(f"  same scene (+1 duckiebot):  {raw_same:6.1f} frames/s  (before {same[0]:.1f}, after {same[1]:.1f})")
    print(f"  map only:                   {raw_bare:6.1f} frames/s  (before {bare[0]:.1f}, after {bare[1]:.1f})")
    print(f"sim service, lockstep, instant-reply stub over Zenoh: {svc:6.1f} frames/s")
    print(f"ratio to raw, same scene: {svc / raw_same:.2f} (goal >= 0.9); to the bare map: {svc / raw_bare:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
