"""Write tests/data/association_*.json: slices of recorded episodes (dolo6, fused6) for the association's tests.

    .venv/bin/python -m tests.make_association_fixtures RUN_FOLDER NAME EPISODE FIRST LAST

e.g. ``runs/dolo6_ego_loops loop_dyn_s0_walk loop_dyn_duckiebots_s0 0 130``. Per frame: DOLO's duckiebots
(score >= the tracker's leader_min_score) with their ground point, box and score; the command the robot
acted on since the last frame (the one answering the frame before); and whether each detection is the
true leader (box IoU >= 0.3 with the sim's leader box). The tests replay them through the association.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Optional

from benchmarks.association_replay import LEADER_IOU, _box
from services.tracker.association import iou
from services.tracker.node import DEFAULTS
from shared import params as params_mod
from tools.eval import episode as episode_mod

DATA = Path(__file__).parent / "data"


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path)
    parser.add_argument("name")
    parser.add_argument("episode")
    parser.add_argument("first", type=int)
    parser.add_argument("last", type=int)
    args = parser.parse_args(argv)
    min_score = float(params_mod.load_params(DEFAULTS)["dolo"]["leader_min_score"])
    episode = episode_mod.load(args.run / "episodes" / args.episode)
    truth = episode.truth_by_seq()
    frames = []
    for seq in range(args.first, args.last + 1):
        sightings, t = episode.sightings["dolo"][seq], truth[seq]
        command = episode.commands.get(seq - 1)
        robots = []
        for o in sightings.objects:
            if o.label != "duckiebot" or o.score < min_score:
                continue
            leader = bool(t.leader_visible and t.leader_box is not None
                          and iou(_box(t.leader_box), _box(o.box)) >= LEADER_IOU)
            robots.append({"x_m": round(o.x_m, 4), "y_m": round(o.y_m, 4), "box": [round(v, 1) for v in _box(o.box)],
                           "score": round(o.score, 3), "leader": leader})
        frames.append({"seq": seq, "stamp": sightings.stamp, "wall_time": round(sightings.wall_time, 4),
                       "command": None if command is None else
                       [round(command.linear_mps, 4), round(command.angular_radps, 4), round(command.wall_time, 4)],
                       "robots": robots})
    meta = {"source": f"{args.run}/episodes/{args.episode} (duckiefollow eval {args.run.name}), "
                      f"frames {args.first}-{args.last}",
            "camera_forward_m": episode.infos[-1].camera_forward_m,
            "what": "DOLO's duckiebots per frame, the command acted on since the last frame, and whether each "
                    f"is the true leader (box IoU >= {LEADER_IOU} with the sim's)"}
    out = DATA / f"association_{args.name}.json"
    out.write_text(json.dumps({"meta": meta, "frames": frames}, separators=(",", ":")))
    print(f"wrote {out} ({len(frames)} frames)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
