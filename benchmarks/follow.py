"""Closed-loop follow benchmark: the whole pipeline in the real sim, scored from ground truth.

    .venv/bin/python benchmarks/follow.py                       # six paper maps x 3 seeds -> docs/follow.md
    .venv/bin/python benchmarks/follow.py --maps ETH_small_intersect --seeds 0 --out /tmp/f.md
    .venv/bin/python benchmarks/follow.py --trackers dolo --runs runs/follow_dolo --out docs/follow_dolo.md
    .venv/bin/python benchmarks/follow.py --trackers aruco,dolo --policy fuse --runs runs/follow_fuse \
        --out docs/follow_fuse.md

Each episode is one pipeline (tools/pipeline.py: router, sim, lane, the trackers of ``--trackers``
(default ArUco alone), planner, each a process, as `duckiefollow up` starts them) in lockstep with its
own router port; the sim scores it
(services/sim/summary.py) and writes the summary as JSON. Episodes run one after another (--jobs 1:
two sims at once on two cores only slow both).

Measures, per the issue:
- completed: the follower left every intersection of a route of >= 4 the leader drove, no collision;
- turn agreement: follower's k-th turn equal to the leader's k-th, over the leader's intersections;
- gap in band: share of frames (after the first second) with camera-to-marker within target +/- band.
A map whose roads have no intersection cannot give a route with turns: it runs a free route and its
intersection columns say so.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from tools.pipeline import Pipeline  # noqa: E402

MAPS = ("ETH_large_intersect", "ETH_small_intersect", "loop_dyn_duckiebots", "loop_obstacles",
        "regress_4way_adam", "udem1")
MIN_INTERSECTIONS = 4


def services(trackers: str) -> list[str]:
    """The pipeline for a tracker set: sim, lane, those trackers, planner."""
    return ["sim", "lane", *[t.strip() for t in trackers.split(",") if t.strip()], "planner"]


def run_episode(map_name: str, seed: int, route: str, max_frames: int, out_dir: Path, timeout_s: float,
                trackers: str = "aruco", policy: str = "") -> dict:
    summary = out_dir / f"{map_name}_{seed}.json"
    log = out_dir / f"{map_name}_{seed}.log"
    summary.unlink(missing_ok=True)
    sim_args = ["--map", map_name, "--seed", str(seed), "--route", route, "--max-frames", str(max_frames),
                "--exit-on-done", "--summary", str(summary)]
    started = time.monotonic()
    with open(log, "w") as fh:
        # The pipeline as `duckiefollow up --services ... --until sim` runs it, every line in one prefixed log.
        with Pipeline(console=fh) as pipe:
            pipe.start_services(services(trackers),
                                extra={"sim": sim_args, "planner": ["--policy", policy] if policy else []})
            try:
                code = pipe.children["sim"].wait(max(1.0, timeout_s - (time.monotonic() - started)))
            except subprocess.TimeoutExpired:
                code = -1
    wall = time.monotonic() - started
    if not summary.exists():
        return {"map_name": map_name, "seed": seed, "route": route, "error": f"no summary (exit {code}, see {log})",
                "wall_s": wall}
    result = json.loads(summary.read_text())
    result.update(wall_s=wall, exit_code=code)
    return result


def episode(map_name: str, seed: int, args, out_dir: Path) -> dict:
    r = run_episode(map_name, seed, f"random:{args.turns}", args.max_frames, out_dir, args.timeout,
                    args.trackers, args.policy)
    if "error" in r:
        text = (out_dir / f"{map_name}_{seed}.log").read_text()
        if "sim ERROR" in text and "intersection" in text:
            # A map without intersections: a free route (no turns) still measures lane, gap and collisions.
            r = run_episode(map_name, seed, "", args.free_frames, out_dir, args.timeout, args.trackers,
                            args.policy)
            r["no_intersections"] = True
    return r


def score(r: dict) -> dict:
    if "error" in r:
        return dict(ok=False, completed=False, agreed=0, leader=0, band=0.0)
    leader = len(r["leader_turns"])
    completed = (leader >= MIN_INTERSECTIONS and r["intersections"] >= leader and r["collisions"] == 0)
    return dict(ok=True, completed=completed, agreed=r["turns_agreed"], leader=leader, band=r["gap_in_band"])


def bar(done: int, total: int, width: int = 30) -> str:
    filled = int(width * done / total) if total else width
    return f"[{'#' * filled}{'.' * (width - filled)}] {done}/{total}"


def markdown(results: list[dict], args) -> str:
    rows = ["| map | seed | route | intersections (follower/leader) | turns agreed | collisions | off-road "
            "| gap in band | completed | sim s | wall s |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        s = score(r)
        if "error" in r:
            rows.append(f"| {r['map_name']} | {r['seed']} | {r['route']} | error: {r['error']} | | | | | no | | "
                        f"{r['wall_s']:.0f} |")
            continue
        route = r["route"] or "(none: no intersections)"
        rows.append(f"| {r['map_name']} | {r['seed']} | {route} | {r['intersections']}/{s['leader']} "
                    f"| {s['agreed']}/{s['leader']} | {r['collisions']} | {r['off_road']} | {r['gap_in_band']:.0%} "
                    f"| {'yes' if s['completed'] else 'no'} | {r['sim_time_s']:.0f} | {r['wall_s']:.0f} |")
    scored = [score(r) for r in results]
    with_route = [s for r, s in zip(results, scored) if not r.get("no_intersections")]
    completed = sum(s["completed"] for s in with_route)
    agreed = sum(s["agreed"] for s in with_route)
    leader = sum(s["leader"] for s in with_route)
    crossed = sum(r["intersections"] for r in results if "error" not in r and not r.get("no_intersections"))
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
    no_int = sorted({r["map_name"] for r in results if r.get("no_intersections")})
    note = (f"\nMaps with no intersection on their roads (a free route, no turns; left out of the first two "
            f"rows): {', '.join(no_int)}.\n" if no_int else "")
    hits = [f"- {r['map_name']} seed {r['seed']}: {hit}" for r in results for hit in r.get("collided_with", [])]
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


def _relative(path: str) -> str:
    try:
        return str(Path(path).resolve().relative_to(REPO))
    except ValueError:
        return path


def rerun_flags(args) -> str:
    flags = f" --turns {args.turns}" if args.turns != 6 else ""
    if args.trackers != "aruco":
        flags += f" --trackers {args.trackers}"
    if args.policy:
        flags += f" --policy {args.policy}"
    if args.trackers != "aruco" or args.policy:
        flags += f" --runs {_relative(args.runs)} --out {_relative(args.out)}"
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
    p.add_argument("--jobs", type=int, default=1, help="episodes at once (only 1 is supported: one sim at a time)")
    p.add_argument("--runs", default=str(REPO / "runs/follow"), help="logs and summaries per episode")
    p.add_argument("--out", default=str(REPO / "docs/follow.md"))
    p.add_argument("--table-only", action="store_true", help="write the table from the last results.json, run nothing")
    p.add_argument("--merge", action="store_true",
                   help="rerun only these maps/seeds and replace their rows in the last results.json; the table "
                        "covers every episode there")
    args = p.parse_args(argv)
    if args.jobs != 1:
        p.error("--jobs 1 only: the sim needs a core of its own")
    out_dir = Path(args.runs)
    out_dir.mkdir(parents=True, exist_ok=True)
    plan = [(m, int(s)) for m in args.maps.split(",") for s in args.seeds.split(",")]
    if args.table_only:
        plan, args.merge = [], True
    results = []
    earlier = []
    if args.merge and (out_dir / "results.json").exists():
        earlier = [r for r in json.loads((out_dir / "results.json").read_text())
                   if (r["map_name"], r["seed"]) not in set(plan)]
    print(bar(0, len(plan)), flush=True)
    for i, (m, s) in enumerate(plan, start=1):
        r = episode(m, s, args, out_dir)
        results.append(r)
        sc = score(r)
        detail = r.get("error") or (f"{r['intersections']}/{sc['leader']} intersections, agreed {sc['agreed']}, "
                                    f"collisions {r['collisions']}, gap in band {r['gap_in_band']:.0%}")
        print(f"{bar(i, len(plan))} {m} seed {s}: {detail} ({r['wall_s']:.0f} s)", flush=True)
        (out_dir / "results.json").write_text(json.dumps(earlier + results, indent=1))
    if args.merge:
        order = {m: i for i, m in enumerate(MAPS)}
        results = sorted(earlier + results, key=lambda r: (order.get(r["map_name"], 99), r["seed"]))
    table = markdown(results, args)
    print(table)
    tracker_text = {"aruco": "ArUco tracker", "dolo": "DOLO tracker"}.get(args.trackers,
                                                                          f"trackers {args.trackers}")
    policy_text = f" (planner policy `{args.policy}`)" if args.policy else ""
    header = (f"# Follow benchmark: {args.trackers}{policy_text}\n\nThe closed loop in the real gym-duckietown sim: "
              f"router, sim, lane, {tracker_text}{policy_text} and planner as separate processes, lockstep, route "
              "`random:"
              f"{args.turns}` per map and seed, scored by the sim from ground truth (`services/sim/summary.py`). "
              "The planner never reads ground truth.\n\n"
              f"Rerun: `.venv/bin/python benchmarks/follow.py{rerun_flags(args)}` (about a minute or two per "
              "episode on 2 cores). "
              f"A rerun rewrites the tables and keeps the notes from \"{NOTES_HEADING[3:]}\" on: check they still "
              "hold.\n\n")
    write_report(Path(args.out), header + table)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
