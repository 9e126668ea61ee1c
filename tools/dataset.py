"""`duckiefollow dataset`: record sim episodes (camera, camera info, ground truth) to files.

    duckiefollow dataset -o runs/data --maps ETH_small_intersect,udem1 --seeds 0,1 --frames 300 \\
        -- --autopilot --autopilot-noise 0.5

Each (map, seed) gets its own pipeline: a router on a free port, its own sim process (with
the follower on autopilot, so no planner is needed) and one recording file
`<map>_s<seed>.dfrec`. Arguments after `--` go to the sim. Frames lost on the
way (a gap in seq) are counted and reported, not hidden.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import threading
import time
from pathlib import Path

from tqdm import tqdm

from shared import bus, keys, schema
from shared.recording import RecordingWriter
from tools.pipeline import Pipeline

SIM_START_TIMEOUT_S = 60.0


def record_episode(out: Path, map_name: str, seed: int, frames: int, sim_args: list[str],
                   robot: str = keys.DEFAULT_ROBOT, progress: bool = True) -> dict:
    """Run one sim episode to completion and record it; returns counts."""
    log_path = out.with_suffix(".sim.log")
    image_key, info_key = keys.CAMERA_IMAGE.key(robot), keys.CAMERA_INFO.key(robot)
    wanted = (image_key, info_key, keys.SIM_TRUTH.key(), keys.SIM_EPISODE.key())
    lock = threading.Lock()
    images = 0
    seqs: list[int] = []
    with Pipeline(robot=robot) as pipe, bus.Node("dataset", pipe.bus_args(), handle_signals=False) as node, \
            RecordingWriter(out, {"map": map_name, "seed": seed, "sim_args": sim_args}) as writer:
        bar = tqdm(total=frames, desc=f"{map_name} seed {seed}", unit="frame", disable=not progress)

        def on_sample(sample) -> None:
            nonlocal images
            key = str(sample.key_expr)
            if key not in wanted:
                return
            payload = sample.payload.to_bytes()
            with lock:
                writer.write(key, payload)
                if key == image_key:
                    images += 1
                    bar.update(1)
                    try:
                        seqs.append(schema.decode(payload, schema.Image, key).seq)
                    except schema.SchemaError:
                        pass  # kept in the file as it came; readers report it

        node.subscribe_raw(f"{keys.ROOT}/**", on_sample)
        time.sleep(0.3)  # the subscription reaches the router before the sim's first frame
        sim = pipe.start("sim", ["--map", map_name, "--seed", str(seed), "--max-frames", str(frames), *sim_args],
                         log_path=log_path)
        code = sim.wait(timeout=SIM_START_TIMEOUT_S + frames * 2.0)
        time.sleep(0.5)  # the last frames in flight
        with lock:
            bar.close()
            written = writer.count
    if code != 0:
        raise RuntimeError(f"sim exited with {code} on {map_name} seed {seed}; see {log_path}:\n"
                           + log_path.read_text()[-2000:])
    lost = (max(seqs) - min(seqs) + 1 - len(set(seqs))) if seqs else 0
    return {"file": str(out), "messages": written, "images": images, "lost": lost}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    sim_args: list[str] = []
    if "--" in argv:
        cut = argv.index("--")
        argv, sim_args = argv[:cut], argv[cut + 1:]
    parser = argparse.ArgumentParser(prog="duckiefollow dataset", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", required=True, help="folder for the recordings")
    parser.add_argument("--maps", default="ETH_small_intersect", help="comma-separated map names")
    parser.add_argument("--seeds", default="0", help="comma-separated seeds")
    parser.add_argument("--frames", type=int, default=300, help="frames per episode")
    args = parser.parse_args(argv)
    out_dir = Path(args.output)
    out_dir.mkdir(parents=True, exist_ok=True)
    failures = 0
    for map_name in [m for m in args.maps.split(",") if m]:
        for seed in [int(s) for s in args.seeds.split(",") if s]:
            path = out_dir / f"{map_name}_s{seed}.dfrec"
            try:
                result = record_episode(path, map_name, seed, args.frames, sim_args)
                lost = f", {result['lost']} LOST in transit" if result["lost"] else ""
                print(f"{path}: {result['images']} frames, {result['messages']} messages{lost}")
            except (RuntimeError, subprocess.TimeoutExpired, FileNotFoundError) as err:  # PipelineError is one
                failures += 1
                print(f"FAILED {map_name} seed {seed}: {err}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
