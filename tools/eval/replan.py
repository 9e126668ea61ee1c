"""`duckiefollow replan EPISODE`: the planner run again over a recorded episode, off the bus.

    duckiefollow replan runs/dolo6/episodes/udem1_s2                        where today's planner differs
    duckiefollow replan runs/dolo6/episodes/udem1_s2 --from 1950 --to 2050 --every 3
    duckiefollow replan EPISODE --drive recorded --set road.gate_sigmas=2   a change, on the recorded path

The planner core gets each recorded frame's inputs in the node's order (the frame's sightings and
targets, then its lane estimate), with the camera's place from the recording's CameraInfo, and
the parameters the service would load with the options the episode ran with (an evaluation
episode's episode.json: its policy and planner_set, printed to stderr), ``--policy`` and ``--set``
(as the service takes it) over them. ``--drive own`` (the
default) gives the odometry the planner's own commands: for a recording made by the same code and
parameters, every command comes out as recorded, so any difference is a change of behaviour, and
the first frame where it differs is where to look. ``--drive recorded`` gives the odometry the
recorded commands instead, so a changed planner stays on the path the robot really drove, and
what it would have decided there can be read frame by frame.

A frame's row: the planner's state and its command (and the recorded one where they differ), the
lane estimate, the sim's truth (tile, lane offset and heading, the leader's distance, bearing and
yaw, whether it was in view) and each tracker's Target. A missing or unreadable episode exits 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Optional

from services.planner import params as planner_params
from services.planner.core import Planner
from shared import schema
from tools.eval import episode as episode_mod
from tools.eval.suite import set_items

SAME = 1e-6  # commands closer than this (m/s, rad/s) are the same


@dataclass
class Frame:
    seq: int
    state: str
    command: tuple[float, float]
    recorded: Optional[tuple[float, float]]
    fired: list[tuple[str, str, str]] = field(default_factory=list)

    @property
    def differs(self) -> bool:
        return self.recorded is not None and max(abs(a - b) for a, b in zip(self.command, self.recorded)) > SAME


def replan(episode: episode_mod.Episode, params: planner_params.PlannerParams, drive: str = "own",
           policy: Optional[str] = None, camera_forward_m: Optional[float] = None) -> Iterator[Frame]:
    """Each lane frame of ``episode`` answered again by a fresh planner; ``drive``: "own" or "recorded"."""
    if drive not in ("own", "recorded"):
        raise ValueError(f"drive must be 'own' or 'recorded', not {drive!r}")
    if camera_forward_m is None:
        if not episode.infos:
            raise ValueError("the recording has no CameraInfo: give the camera's place (camera_forward_m)")
        camera_forward_m = episode.infos[-1].camera_forward_m
    planner = Planner(params, policy, camera_forward_m=camera_forward_m)
    for seq in sorted(episode.lanes):
        for name, by_seq in episode.sightings.items():
            if seq in by_seq:
                planner.observe_sightings(name, by_seq[seq])
        targets = [(name, by_seq[seq]) for name, by_seq in episode.targets.items() if seq in by_seq]
        cmd, _ = planner.step(episode.lanes[seq], targets)
        rec = episode.commands.get(seq)
        recorded = (rec.linear_mps, rec.angular_radps) if rec is not None else None
        if drive == "recorded" and recorded is not None:
            planner._last_cmd = recorded  # what the odometry integrates over the next frame
        yield Frame(seq, planner.fsm.state, (cmd.linear_mps, cmd.angular_radps), recorded, list(planner.fired))


def _deg(angle: Optional[float]) -> str:
    return "   -" if angle is None else f"{math.degrees(angle):+4.0f}"


def _lane(lane: schema.LaneEstimate) -> str:
    if not lane.valid:
        return f"{lane.status:<22}"
    line = "" if lane.stop_line_distance_m is None else f" line {lane.stop_line_distance_m:.2f}"
    return f"{lane.status[:7]:<7} {lane.lateral_offset_m:+.3f} {_deg(lane.heading_rad)}{line}"


def _truth(t: Optional[schema.GroundTruth]) -> str:
    if t is None:
        return "no truth"
    offset = "   -  " if t.lane_offset_m is None else f"{t.lane_offset_m:+.3f}"
    return (f"{t.tile_kind[:6]:<6} {offset} {_deg(t.lane_heading_rad)} | leader {t.leader_distance_m:.2f} m "
            f"{_deg(t.leader_bearing_rad)} {_deg(t.leader_yaw_rad)}{' ' if t.leader_visible else ' unseen'}")


def _target(name: str, target: schema.Target) -> str:
    if not target.found:
        return f"{name} -{(' ' + target.track_event) if target.track_event else ''}"
    event = f" {target.track_event}" if target.track_event else ""
    return f"{name} {target.distance_m:.2f} {_deg(target.bearing_rad)} {_deg(target.yaw_rad)}{event}"


def row(frame: Frame, episode: episode_mod.Episode, truth: dict[int, schema.GroundTruth]) -> str:
    v, w = frame.command
    cmd = f"v {v:4.2f} w {w:+5.2f}"
    if frame.differs:
        cmd += f" (recorded {frame.recorded[0]:4.2f} {frame.recorded[1]:+5.2f})"
    targets = " ".join(_target(n, by_seq[frame.seq]) for n, by_seq in sorted(episode.targets.items())
                       if frame.seq in by_seq)
    fired = "".join(f"  [{event}: {to}]" for _, event, to in frame.fired)
    return (f"{frame.seq:5d} {frame.state[:14]:<14} {cmd} | lane {_lane(episode.lanes[frame.seq])} | "
            f"truth {_truth(truth.get(frame.seq))} | {targets}{fired}")


def episode_options(spec: dict) -> tuple[Optional[str], list[str]]:
    """The planner's policy and --set items an evaluation episode ran with (its episode.json, as the runner
    passes them to the planner): replanned without them, the commands differ from the first frame."""
    return spec.get("policy") or None, set_items(spec.get("planner_set", {}))


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="duckiefollow replan", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("episode", type=Path, help="an episode folder (or its recording file)")
    parser.add_argument("--drive", choices=("own", "recorded"), default="own",
                        help="what the odometry integrates: the planner's own commands, or the recorded ones")
    parser.add_argument("--from", dest="first", type=int, default=None, help="first frame (seq) to print")
    parser.add_argument("--to", dest="last", type=int, default=None, help="last frame (seq) to print")
    parser.add_argument("--every", type=int, default=1, help="print every Nth frame of the range")
    parser.add_argument("--policy", default=None,
                        help="the planner's tracker policy (default: the episode's, from its episode.json; else "
                             "the planner's own)")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="GROUP.KEY=VALUE",
                        help="override a planner parameter, as the service's --set does (repeatable), over the "
                             "episode's own (its episode.json's planner_set)")
    args = parser.parse_args(argv)
    if args.every < 1:
        parser.error("--every must be 1 or more")
    if not args.episode.exists():
        print(f"duckiefollow replan: no such episode: {args.episode}", file=sys.stderr)
        return 2
    try:
        episode = episode_mod.load(args.episode)
        policy, sets = episode_options(episode.spec or {})
        if args.policy is not None:
            policy = args.policy
        taken = ([f"--policy {policy}"] if policy and args.policy is None else []) + [f"--set {s}" for s in sets]
        if taken:
            print(f"the episode's planner options (episode.json): {' '.join(taken)}", file=sys.stderr)
        params = planner_params.load(sets=[*sets, *args.sets])
    except (OSError, ValueError) as exc:
        print(f"duckiefollow replan: {args.episode}: {exc}", file=sys.stderr)
        return 2
    if not episode.lanes:
        print(f"duckiefollow replan: {args.episode}: no lane estimates recorded, nothing to replan", file=sys.stderr)
        return 2
    truth = episode.truth_by_seq()
    printing = args.first is not None or args.last is not None
    first = args.first if args.first is not None else -1
    last = args.last if args.last is not None else math.inf
    frames = differing = 0
    first_difference = None
    try:
        for frame in replan(episode, params, args.drive, policy):
            frames += 1
            if frame.differs:
                differing += 1
                first_difference = frame.seq if first_difference is None else first_difference
            if printing and first <= frame.seq <= last and (frame.seq - first) % args.every == 0:
                print(row(frame, episode, truth))
    except ValueError as exc:
        print(f"duckiefollow replan: {args.episode}: {exc}", file=sys.stderr)
        return 2
    where = "" if first_difference is None else f"; the first at frame {first_difference}"
    print(f"{frames} frames replanned (odometry on the {args.drive} commands): {differing} commands differ "
          f"from the recording{where}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
