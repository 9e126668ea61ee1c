"""How well DOLO places the leader when its box is cut by the image's side, from recorded episodes.

    .venv/bin/python -m benchmarks.dolo_cut_boxes runs/realistic_s15/episodes/loop_dyn_*

The leader leaves the view by the image's side in every bend. What DOLO reads of the part still in view feeds
the tracker's association (its track's last position, velocity and heading before the loss), so its error
decides where the track predicts the leader while it is out of view. For each recorded DOLO detection of the
leader (box IoU >= 0.3 with the sim's true leader box): the ground point against the truth's leader centre (in
the camera's ground frame) and the yaw against the truth's relative yaw, split by whether the box touches the
image's left or right side (within ``--edge-px``). Prints median and p90 of both, per split.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from benchmarks.association_replay import LEADER_IOU, _box
from services.tracker.association import iou
from shared.geometry import wrap_angle
from tools.eval import episode as episode_mod


@dataclass(frozen=True)
class LeaderError:
    cut: bool  # the box touches the image's left or right side
    position_m: float  # ground point to the truth's leader centre
    yaw_deg: float  # |yaw - the truth's relative yaw|


def leader_errors(episode: episode_mod.Episode, edge_px: float = 1.0, tracker: str = "dolo") -> list[LeaderError]:
    width = episode.infos[-1].width if episode.infos else 640
    forward = episode.infos[-1].camera_forward_m if episode.infos else 0.066
    truth = episode.truth_by_seq()
    rows = []
    for seq, frame in sorted(episode.sightings.get(tracker, {}).items()):
        t = truth.get(seq)
        if t is None or t.leader_box is None:
            continue
        leader_box = _box(t.leader_box)
        # The truth's leader centre in the camera's ground frame (x ahead, y left), as DOLO's ground point is.
        c, s = math.cos(t.follower.theta), math.sin(t.follower.theta)
        dx = t.leader.x - (t.follower.x + forward * c)
        dy = t.leader.y - (t.follower.y + forward * s)
        x, y = c * dx + s * dy, -s * dx + c * dy
        for o in frame.objects:
            box = _box(o.box)
            if o.label != "duckiebot" or iou(leader_box, box) < LEADER_IOU:
                continue
            cut = box[0] <= edge_px or box[2] >= width - edge_px
            rows.append(LeaderError(cut, math.hypot(o.x_m - x, o.y_m - y),
                                    abs(math.degrees(wrap_angle(o.yaw_rad - t.leader_yaw_rad)))))
    return rows


def summary(rows: list[LeaderError]) -> dict[str, Optional[dict[str, float]]]:
    """{"whole": ..., "cut": ...}: n, position median / p90 (m), yaw median / p90 (deg); None where no row."""
    out: dict[str, Optional[dict[str, float]]] = {}
    for name, cut in (("whole", False), ("cut", True)):
        pos = np.array([r.position_m for r in rows if r.cut == cut])
        yaw = np.array([r.yaw_deg for r in rows if r.cut == cut])
        out[name] = None if pos.size == 0 else {
            "n": int(pos.size), "position_p50_m": float(np.median(pos)),
            "position_p90_m": float(np.percentile(pos, 90)),
            "yaw_p50_deg": float(np.median(yaw)), "yaw_p90_deg": float(np.percentile(yaw, 90))}
    return out


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.dolo_cut_boxes", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("episodes", nargs="+", type=Path, help="episode folders (or recording files)")
    parser.add_argument("--edge-px", type=float, default=1.0, help="a box this near the side is cut (default 1)")
    args = parser.parse_args(argv)
    rows: list[LeaderError] = []
    for folder in args.episodes:
        try:
            episode = episode_mod.load_with_sightings(folder, "dolo")
        except (OSError, ValueError) as err:
            print(f"error: {folder}: {err}", file=sys.stderr)
            return 2
        rows += leader_errors(episode, args.edge_px)
    print(f"{len(args.episodes)} episodes, {len(rows)} DOLO detections of the leader")
    print("| box | detections | position median / p90 | yaw median / p90 |")
    print("|---|---|---|---|")
    for name, s in summary(rows).items():
        if s is None:
            print(f"| {name} | 0 | – | – |")
        else:
            print(f"| {name} | {s['n']} | {100 * s['position_p50_m']:.1f} / {100 * s['position_p90_m']:.1f} cm | "
                  f"{s['yaw_p50_deg']:.0f} / {s['yaw_p90_deg']:.0f} deg |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
