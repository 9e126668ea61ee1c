"""Closed-loop follow benchmark: the paper6 suite with a chosen tracker set, as one table in docs/.

    .venv/bin/python benchmarks/follow.py                       # six paper maps x 3 seeds -> docs/follow.md
    .venv/bin/python benchmarks/follow.py --maps ETH_small_intersect --seeds 0 --out /tmp/f.md
    .venv/bin/python benchmarks/follow.py --trackers dolo --runs runs/follow_dolo --out docs/follow_dolo.md
    .venv/bin/python benchmarks/follow.py --trackers aruco,dolo --policy fuse --runs runs/follow_fuse \\
        --out docs/follow_fuse.md

A thin use of `duckiefollow eval` (tools/eval): the episodes are evals/paper6.yaml's, with
the tracker set, policy and turns of the flags; each is run, recorded and scored by the
eval package into ``--runs`` (its report.md has every metric and picture), and a rerun
skips episodes already finished. This script only writes the three headline measures
and a row per episode, the table the README quotes:

- completed: the follower left every intersection of a route of >= 4 the leader drove, no collision;
- turn agreement: follower's k-th turn equal to the leader's k-th, over the leader's intersections;
- gap in band: share of frames (after the first second) with camera-to-marker within target +/- band.
A map whose roads have no intersection cannot give a route with turns: it runs a free route and its
intersection columns say so.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from tools.eval import cli as eval_cli  # noqa: E402
from tools.eval import suite as suite_mod  # noqa: E402

PAPER6 = suite_mod.load("paper6")
MAPS = tuple(dict.fromkeys(e["map"] for e in PAPER6.episodes))
MIN_INTERSECTIONS = 4


def suite_for(args) -> suite_mod.Suite:
    """paper6 with this run's maps, seeds, turns, trackers and policy."""
    defaults = {"route": f"random:{args.turns}", "trackers": args.trackers, "policy": args.policy,
                "max_frames": args.max_frames, "free_frames": args.free_frames, "timeout_s": args.timeout}
    default = args.turns == 6 and args.trackers == "aruco" and not args.policy
    # With the default flags this is paper6 itself (the same episodes, so the same run folder serves both).
    data = {"name": "paper6" if default else "follow", "description": f"paper6 with trackers {args.trackers}",
            "defaults": defaults,
            "matrix": {"maps": args.maps.split(","), "seeds": [int(s) for s in args.seeds.split(",")]}}
    return suite_mod.from_dict(data, PAPER6.path)


def score(r: dict) -> dict:
    if "error" in r:
        return dict(ok=False, completed=False, agreed=0, leader=0, band=0.0)
    route = r["route"]
    return dict(ok=True, completed=route["completed"], agreed=route["turns_agreed"],
                leader=route["leader_intersections"], band=r["following"]["in_band"])


def markdown(results: list[dict]) -> str:
    rows = ["| map | seed | route | intersections (follower/leader) | turns agreed | same tiles | collisions "
            "| off-road | gap in band | completed | sim s | wall s |", "|---" * 12 + "|"]
    for r in results:
        s = score(r)
        if "error" in r:
            rows.append(f"| {r['map']} | {r['seed']} | {r.get('route_name', '')} | error: {r['error']} "
                        f"| | | | | | no | | {r.get('wall_s') or 0:.0f} |")
            continue
        route = r["route"]
        turns = "".join(t[0] for t in route["leader_turns"]) or "(none: no intersections)"
        rows.append(f"| {r['map']} | {r['seed']} | {turns} | {route['follower_intersections']}/{s['leader']} "
                    f"| {s['agreed']}/{s['leader']} | {'yes' if route['same_tiles'] else 'no'} "
                    f"| {r['safety']['collisions']} | {r['safety']['off_road']} | {s['band']:.0%} "
                    f"| {'yes' if s['completed'] else 'no'} | {r['sim_time_s']:.0f} | {r.get('wall_s') or 0:.0f} |")
    scored = [score(r) for r in results]
    with_route = [s for r, s in zip(results, scored) if "error" in r or not r["route"]["no_intersections"]]
    completed = sum(s["completed"] for s in with_route)
    agreed = sum(s["agreed"] for s in with_route)
    leader = sum(s["leader"] for s in with_route)
    crossed = sum(r["route"]["follower_intersections"] for r in results if "error" not in r)
    bands = [s["band"] for s in scored if s["ok"]]
    band = sum(bands) / len(bands) if bands else 0.0
    lines = [
        "| measure | value | goal | met |", "|---|---|---|---|",
        f"| episodes completing a route of >= {MIN_INTERSECTIONS} intersections without collision "
        f"| {completed}/{len(with_route)} = {completed / max(1, len(with_route)):.0%} | >= 90% "
        f"| {'yes' if with_route and completed / len(with_route) >= 0.9 else 'no'} |",
        f"| turn agreement with the leader, over the leader's intersections (one not reached counts as missed) "
        f"| {agreed}/{leader} = {agreed / max(1, leader):.1%} | >= 95% "
        f"| {'yes' if leader and agreed / leader >= 0.95 else 'no'} |",
        f"| turn agreement over the intersections the follower crossed | {agreed}/{crossed} = "
        f"{agreed / max(1, crossed):.1%} | (>= 95%) | {'yes' if crossed and agreed / crossed >= 0.95 else 'no'} |",
        f"| time with the gap in band (mean over episodes) | {band:.1%} | >= 85% | {'yes' if band >= 0.85 else 'no'} |",
    ]
    no_int = sorted({r["map"] for r in results if "error" not in r and r["route"]["no_intersections"]})
    note = (f"\nMaps with no intersection on their roads (a free route, no turns; left out of the first two "
            f"rows): {', '.join(no_int)}.\n" if no_int else "")
    hits = [f"- {r['map']} seed {r['seed']}: t {hit['t']:.1f} s, tile {tuple(hit['tile']) if hit.get('tile') else '?'}"
            f": {hit['what']}" for r in results if "error" not in r for hit in r["safety"]["collided_with"]]
    hit_text = ("\nWhat the follower touched (from the sim's ground truth):\n\n" + "\n".join(hits) + "\n"
                if hits else "")
    return "\n".join(lines) + "\n" + note + "\nPer episode:\n\n" + "\n".join(rows) + "\n" + hit_text


NOTES_HEADING = "## Reading this table"


def write_report(path: Path, generated: str) -> None:
    """Write the generated tables; hand-written notes already in the file (from ``NOTES_HEADING`` on) are kept,
    so a rerun refreshes the figures without losing what people wrote about them (check they still hold)."""
    notes = ""
    if path.exists():
        old = path.read_text()
        if NOTES_HEADING in old:
            notes = "\n" + old[old.index(NOTES_HEADING):]
    path.write_text(generated + notes)


def rerun_flags(args) -> str:
    flags = f" --turns {args.turns}" if args.turns != 6 else ""
    if args.trackers != "aruco":
        flags += f" --trackers {args.trackers}"
    if args.policy:
        flags += f" --policy {args.policy}"
    if args.trackers != "aruco" or args.policy:
        flags += f" --runs {eval_cli.relative(Path(args.runs))} --out {eval_cli.relative(Path(args.out))}"
    return flags


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--maps", default=",".join(MAPS))
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--turns", type=int, default=6, help="route random:N (N turns)")
    p.add_argument("--max-frames", type=int, default=4500, help="cap per episode (30 frames per sim second)")
    p.add_argument("--free-frames", type=int, default=1800, help="episode length on maps with no intersection")
    p.add_argument("--timeout", type=float, default=900.0, help="wall-clock cap per episode (s)")
    p.add_argument("--trackers", default="aruco",
                   help="comma-separated tracker services to run (process table names): aruco, dolo or aruco,dolo")
    p.add_argument("--policy", default="",
                   help="the planner's tracker policy (prefer=NAME,... or fuse); default: the planner's own")
    p.add_argument("--runs", default=str(REPO / "runs/paper6"),
                   help="the eval run folder (recordings, report); the default is `duckiefollow eval paper6`'s")
    p.add_argument("--out", default=str(REPO / "docs/follow.md"))
    p.add_argument("--force", action="store_true", help="rerun episodes already finished in --runs")
    p.add_argument("--table-only", action="store_true", help="write the table from --runs/metrics.json, run nothing")
    args = p.parse_args(argv)
    run_dir = Path(args.runs)
    if args.table_only:
        metrics = json.loads((run_dir / eval_cli.METRICS).read_text())
    else:
        metrics, _ = eval_cli.run(suite_for(args), run_dir, force=args.force)
    table = markdown(metrics["episodes"])
    print(table)
    tracker_text = {"aruco": "ArUco tracker", "dolo": "DOLO tracker"}.get(args.trackers,
                                                                          f"trackers {args.trackers}")
    policy_text = f" (planner policy `{args.policy}`)" if args.policy else ""
    wall = sum(r.get("wall_s") or 0 for r in metrics["episodes"])
    header = (f"# Follow benchmark: {args.trackers}{policy_text}\n\nThe closed loop in the real gym-duckietown sim: "
              f"router, sim, lane, {tracker_text}{policy_text} and planner as separate processes, lockstep, route "
              f"`random:{args.turns}` per map and seed, recorded and scored from ground truth by `duckiefollow eval` "
              f"(the full report: `{eval_cli.relative(run_dir / 'report.md')}`). The planner never reads ground truth."
              f"\n\nRerun: `.venv/bin/python benchmarks/follow.py{rerun_flags(args)}` ({wall / 60:.0f} min of "
              f"episodes on this machine, 2 cores). "
              f"A rerun rewrites the tables and keeps the notes from \"{NOTES_HEADING[3:]}\" on: check they still "
              "hold.\n\n")
    write_report(Path(args.out), header + table)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
