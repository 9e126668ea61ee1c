"""Render a recorded closed-loop episode's camera again, every frame, for the lane detector.

    .venv-sim/bin/python benchmarks/capture_episode_frames.py runs/realistic_s8/episodes/udem1_s11 \
        --out runs/episode_frames [--from 0 --to 1200]

An evaluation run records every 10th camera frame, half size (evals/*.yaml ``frames``), which is too
few for the lane service's marking memory. This puts the real sim's follower at each recorded truth
pose, and the leader at its own, and renders the camera again: the path the follower really drove,
with its cut bends and its offsets, not the autopilot's of benchmarks/capture_lane_sequences.py.
Written in that script's layout (JPEG frames and frames.jsonl with the truth, the recorded command
that moved the robot on to the next frame and dt), so benchmarks/lane_memory.py reads it as it is.

Other moving robots (loop_dyn_duckiebots) stand where the map puts them: the sim is not stepped.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run as a script: shared/ lives there


def capture(episode_dir: Path, out: Path, first: int, last: int, quality: int) -> int:
    import numpy as np

    from services.sim.route import RouteError
    from services.sim.world import EpisodeConfig, World, WorldConfig, _sim_pos
    from tools.eval import episode as episode_mod

    spec = json.loads((episode_dir / "episode.json").read_text())
    recorded = episode_mod.load(episode_dir)
    if not recorded.truths:
        raise SystemExit(f"error: {episode_dir}: the recording has no ground truth (sim.truth) to render from")
    try:
        world = World(WorldConfig(), EpisodeConfig(map_name=spec["map"], seed=int(spec["seed"]), route=spec["route"]))
    except RouteError:  # the suite's free-route fallback: the map has no intersections
        world = World(WorldConfig(), EpisodeConfig(map_name=spec["map"], seed=int(spec["seed"]), route=""))
    folder = out / episode_dir.name
    folder.mkdir(parents=True, exist_ok=True)
    info = world.camera_info()
    camera = dict(width=info.width, height=info.height, K=info.K, D=info.D, camera_height_m=info.camera_height_m,
                  camera_pitch_rad=info.camera_pitch_rad, camera_forward_m=info.camera_forward_m)
    truths = [t for t in recorded.truths if first <= t.seq <= last]
    with open(folder / "frames.jsonl", "w") as rows:
        for k, truth in enumerate(truths):
            if k % 300 == 0:
                print(f"{episode_dir.name}: frame {k} of {len(truths)}", flush=True)  # the sim's venv has no tqdm
            f, lead = truth.follower, truth.leader
            world.sim.place_ego(_sim_pos(np.array([f.x, f.y])), f.theta)
            world.leader_bot.set_pose(_sim_pos(np.array([lead.x, lead.y])), lead.theta)
            name = f"{truth.seq:05d}.jpg"
            cv2.imwrite(str(folder / name), cv2.cvtColor(world.render(), cv2.COLOR_RGB2BGR),
                        [cv2.IMWRITE_JPEG_QUALITY, quality])
            command = recorded.commands.get(truth.seq)  # the robot acted on it until the next frame
            following = truths[k + 1].stamp - truth.stamp if k + 1 < len(truths) else world.dt
            rows.write(json.dumps(dict(
                file=name, tile_kind=truth.tile_kind, lane_offset_m=truth.lane_offset_m,
                lane_heading_rad=truth.lane_heading_rad, pose=[f.x, f.y, f.theta],
                linear_mps=command.linear_mps if command else 0.0,
                angular_radps=command.angular_radps if command else 0.0,
                dt=following, off_road=truth.off_road, leader_visible=truth.leader_visible, camera=camera)) + "\n")
    return len(truths)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("episodes", nargs="+", type=Path, help="episode folders of an evaluation run")
    parser.add_argument("--out", type=Path, default=Path("runs/episode_frames"))
    parser.add_argument("--from", dest="first", type=int, default=0, help="first frame (seq)")
    parser.add_argument("--to", dest="last", type=int, default=10 ** 9, help="last frame (seq)")
    parser.add_argument("--quality", type=int, default=90, help="JPEG quality")
    args = parser.parse_args(argv)
    for episode_dir in args.episodes:
        if not (episode_dir / "episode.json").exists():
            print(f"error: {episode_dir}: no episode.json (not an episode folder of an evaluation run)",
                  file=sys.stderr)
            return 2
        n = capture(episode_dir, args.out, args.first, args.last, args.quality)
        print(f"{episode_dir.name}: {n} frames in {args.out / episode_dir.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
