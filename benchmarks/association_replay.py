"""Which robot the DOLO tracker calls the leader, replayed offline over recorded episodes and scored by the truth.

    .venv/bin/python -m benchmarks.association_replay runs/dolo6/episodes/*
    .venv/bin/python -m benchmarks.association_replay runs/dolo6/episodes/loop_* \\
        --set dolo.association.gate_speed_ego_mps=0.3

Each episode's recorded detections (tracker.objects: every duckiebot DOLO saw, with its ground point, box and
score) go through the association again, frame by frame, three ways: without our own motion (as before
ego_motion.py), with the motion dead-reckoned from the recorded planner commands (what the tracker service
does), and with the true motion from the sim (the ceiling). The parameters are the tracker service's
(defaults.yaml's ``dolo`` group, ``--set`` as the service takes it). The recordings carry no colour
histograms, so appearance plays no part here; box overlap and position do.

A detection is the leader when its box overlaps the sim's true leader box by IoU >= 0.3. Per run:
- **right**: frames where the leader was detected and was the one chosen, of the frames where it was detected;
- **wrong frames**: frames where something other than the leader was chosen (another robot, a sign);
- **wrong locks**: locks ("acquired"/"switched") on something that was not the leader.

The commands replayed are the ones recorded, so this says what the association would have chosen on the
path the robot drove, not where a changed tracker would have driven it.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from services.tracker.association import AssociationParams, Candidate, LeaderAssociation, iou
from services.tracker.node import DEFAULTS
from shared import params as params_mod
from shared import schema
from shared.ego_motion import CameraMotion, EgoMotion, EgoMotionParams, camera_motion
from shared.odometry import Pose
from tools.eval import episode as episode_mod

LEADER_IOU = 0.3  # a detection whose box overlaps the true leader box this much is the leader
WAYS = ("no motion", "commands", "true motion")


@dataclass
class Score:
    detected: int = 0  # frames with the leader among the candidates
    right: int = 0
    wrong_frames: int = 0
    wrong_locks: int = 0
    locks: int = 0
    wrong_at: list[int] = field(default_factory=list)  # first frames of wrong stretches, for a look

    def add(self, other: "Score") -> None:
        self.detected += other.detected
        self.right += other.right
        self.wrong_frames += other.wrong_frames
        self.wrong_locks += other.wrong_locks
        self.locks += other.locks


def _box(b: schema.Box) -> np.ndarray:
    return np.array([b.x0, b.y0, b.x1, b.y1], float)


def _pose(p: schema.Pose2D) -> Pose:
    return Pose(p.x, p.y, p.theta)


def replay(episode: episode_mod.Episode, params: AssociationParams, min_score: float, way: str,
           tracker: str = "dolo") -> Score:
    camera_forward = episode.infos[-1].camera_forward_m if episode.infos else EgoMotionParams().camera_forward_m
    truth = episode.truth_by_seq()
    association = LeaderAssociation(params)
    ego = EgoMotion(EgoMotionParams(camera_forward_m=camera_forward))
    score, previous, wrong_run = Score(), None, False
    for seq in sorted(episode.sightings[tracker]):
        frame = episode.sightings[tracker][seq]
        t = truth.get(seq)
        motion: Optional[CameraMotion] = None
        if way == "commands":
            command = episode.commands.get(seq - 1)  # the one the robot acted on since the last frame
            if command is not None:
                ego.on_command(command.linear_mps, command.angular_radps, command.wall_time)
            motion = ego.step(frame.stamp, frame.wall_time)
        elif way == "true motion" and previous is not None and t is not None:
            motion = camera_motion(_pose(previous.follower), _pose(t.follower), camera_forward)
        previous = t
        robots = [o for o in frame.objects if o.label == "duckiebot" and o.score >= min_score]
        candidates = [Candidate(np.array([o.x_m, o.y_m]), _box(o.box), None, o.score) for o in robots]
        decision = association.update(candidates, frame.stamp, motion)
        leader = None
        if t is not None and t.leader_visible and t.leader_box is not None and candidates:
            overlaps = [iou(_box(t.leader_box), c.box) for c in candidates]
            best = int(np.argmax(overlaps))
            leader = best if overlaps[best] >= LEADER_IOU else None
        if leader is not None:
            score.detected += 1
            score.right += int(decision.index == leader)
        wrong = decision.index is not None and decision.index != leader
        score.wrong_frames += int(wrong)
        if wrong and not wrong_run:
            score.wrong_at.append(seq)
        wrong_run = wrong
        if decision.event in ("acquired", "switched"):
            score.locks += 1
            score.wrong_locks += int(wrong)
    return score


def _pct(a: int, b: int) -> str:
    return f"{100.0 * a / b:.1f} %" if b else "–"


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.association_replay", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("episodes", nargs="+", type=Path, help="episode folders (or recording files)")
    parser.add_argument("--tracker", default="dolo", help="the tracker whose detections to replay (default dolo)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a tracker parameter, as the service takes it (dolo.association.gate_m=0.25)")
    parser.add_argument("--ways", default=",".join(WAYS), help=f"which of: {', '.join(WAYS)}")
    parser.add_argument("--worst", action="store_true", help="list where each wrong stretch began")
    args = parser.parse_args(argv)
    ways = [w.strip() for w in args.ways.split(",") if w.strip()]
    unknown = [w for w in ways if w not in WAYS]
    if unknown:
        parser.error(f"--ways: {', '.join(unknown)} unknown (known: {', '.join(WAYS)})")
    try:
        group = params_mod.load_params(DEFAULTS, None, args.set)["dolo"]
        params = AssociationParams.from_params(group.get("association"))
    except (params_mod.ParamError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    totals = {w: Score() for w in ways}
    print(f"| episode | {' | '.join(f'{w}: right, wrong frames, wrong locks' for w in ways)} |")
    print("|---|" + "---|" * len(ways))
    for folder in args.episodes:
        try:
            episode = episode_mod.load_with_sightings(folder, args.tracker)
        except (OSError, ValueError) as err:
            print(f"error: {folder}: {err}", file=sys.stderr)
            return 2
        cells = []
        for way in ways:
            s = replay(episode, params, float(group["leader_min_score"]), way, args.tracker)
            totals[way].add(s)
            cell = f"{_pct(s.right, s.detected)}, {s.wrong_frames}, {s.wrong_locks}/{s.locks}"
            if args.worst and s.wrong_at:
                cell += f" (from {', '.join(map(str, s.wrong_at[:6]))})"
            cells.append(cell)
        name = folder.name if folder.is_dir() else folder.parent.name
        print(f"| {name} | {' | '.join(cells)} |", flush=True)
    print("| **all** | " + " | ".join(f"{_pct(s.right, s.detected)}, {s.wrong_frames}, {s.wrong_locks}/{s.locks}"
                                     for s in totals.values()) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
