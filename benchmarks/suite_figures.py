"""A suite run's headline figures, split by seed and by kind of map, as the README and closing notes state them.

    .venv/bin/python -m benchmarks.suite_figures docs/eval/realistic/metrics.json
    .venv/bin/python -m benchmarks.suite_figures runs/realistic_s13            (its episodes/*/metrics.json)

`duckiefollow eval`'s report gives each episode and the means over all of them; this adds the splits the
realistic suite is judged by, from the same per-episode metrics: lockstep episodes only (the realtime ones are
compared with their lockstep twins in the report), then by seed, the loop maps (no intersections) against
the maps with intersections; and the lane service in the closed loop per tile kind:

- **turns**: the follower's turns that agreed with the leader's, of the leader's;
- **in band**: the mean of the episodes' shares of time with the gap in band, and the same weighted by each
  episode's sim time;
- **over a line**: seconds with a wheel over a lane line over seconds driven, all episodes together;
- **lane**: frames matched to the sim's truth that had an estimate (a frame with none counts against), and
  the heading error's median: the median of the episodes' medians, weighted by their frames with an estimate;
- **out of band**: where the time out of band went, nearer or farther, by the planner's state as it answered
  each frame (the mean over the episodes of their shares, so the rows add up to 100 % less the in-band mean;
  episodes scored before the eval split it are left out of this part, and said so).

A missing file or a folder with no episodes exits 2 with one line saying which.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

from tools.eval.metrics import suite_metrics

TILE_KINDS = ("curve", "straight", "intersection")


def load_episodes(source: Path) -> list[dict]:
    """The episodes of a metrics.json (its ``episodes``) or of a run folder (``episodes/*/metrics.json``)."""
    if source.is_file():
        return json.loads(source.read_text())["episodes"]
    paths = sorted(source.glob("episodes/*/metrics.json"))
    if not paths:
        raise FileNotFoundError(f"{source}: no episodes/*/metrics.json (not a suite's run folder?)")
    return [json.loads(p.read_text()) for p in paths]


def lockstep(episodes: list[dict]) -> list[dict]:
    return [e for e in episodes if e.get("clock", "lockstep") != "realtime"]


def headline(episodes: list[dict]) -> dict:
    """The eval's own suite summary (tools/eval/metrics.py suite_metrics: turns, tiles, guesses, collisions,
    off-road) over ``episodes``, with the shares of the time computed here from the episodes unrounded (the
    summary's means are rounded, and rounded again for print they can differ by a tenth) and the share in
    band weighted by each episode's sim time beside its mean."""
    following = [e["following"] for e in episodes]
    times = [e["sim_time_s"] for e in episodes]
    driven = sum(e["lane"]["survival_s"] for e in episodes)
    return dict(
        suite_metrics(episodes),
        in_band=statistics.mean(f["in_band"] for f in following),
        in_band_time_weighted=sum(f["in_band"] * t for f, t in zip(following, times)) / sum(times),
        below_band=statistics.mean(f["below_band"] for f in following),
        above_band=statistics.mean(f["above_band"] for f in following),
        over_line=sum(e["lane"]["over_line_s"] for e in episodes) / driven if driven else 0.0,
    )


def weighted_median(pairs: list[tuple[float, float]]) -> float:
    """The value at which half the weight of (value, weight) pairs lies below."""
    pairs = sorted(pairs)
    half, seen = sum(w for _, w in pairs) / 2.0, 0.0
    for value, weight in pairs:
        seen += weight
        if seen >= half:
            return value
    raise ValueError("no weight")


def lane_by_tile(episodes: list[dict]) -> dict[str, dict]:
    """Per tile kind: frames, the share with an estimate, the heading error's weighted median (deg)."""
    out = {}
    for kind in TILE_KINDS:
        rows = [e["perception"]["lane"][kind] for e in episodes if e["perception"]["lane"][kind]["frames"]]
        frames = sum(r["frames"] for r in rows)
        if not frames:
            continue
        pairs = [(r["heading_error_median_deg"], r["frames"] * r["valid"]) for r in rows
                 if r["heading_error_median_deg"] is not None and r["valid"]]
        out[kind] = {"frames": frames, "with_estimate": sum(r["frames"] * r["valid"] for r in rows) / frames,
                     "heading_median_deg": weighted_median(pairs) if pairs else None}
    return out


def out_of_band(episodes: list[dict]) -> tuple[list[tuple[str, str, float]], int]:
    """(side, planner state, mean share of the time) over the episodes whose metrics split it, largest first,
    and how many episodes did not."""
    split = [e["following"]["out_of_band_by_state"] for e in episodes if e["following"].get("out_of_band_by_state")]
    totals: dict[tuple[str, str], float] = {}
    for by_state in split:
        for side, shares in by_state.items():
            for state, share in shares.items():
                totals[(side, state)] = totals.get((side, state), 0.0) + share
    rows = [(side, state, total / len(split)) for (side, state), total in totals.items()]
    return sorted(rows, key=lambda r: (-r[2], r[0], r[1])), len(episodes) - len(split)


def _row(name: str, h: dict) -> str:
    return (f"{name:<18} {h['episodes']:>3} episodes | turns {h['turns_agreed']}/{h['leader_turns']} | same tiles "
            f"{h['same_tiles']}/{h['episodes']} | guessed {h['guesses'] or 0} | collisions {h['collisions']} | "
            f"off-road {h['off_road']} | in band {100 * h['in_band']:.1f} % ({100 * h['in_band_time_weighted']:.1f} % "
            f"time-weighted; nearer {100 * h['below_band']:.1f}, farther {100 * h['above_band']:.1f}) | a wheel "
            f"over a line {100 * h['over_line']:.1f} %")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.suite_figures", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=Path, help="a suite's metrics.json, or a run folder of `duckiefollow eval`")
    args = parser.parse_args(argv)
    try:
        episodes = lockstep(load_episodes(args.source))
    except (OSError, ValueError, KeyError) as exc:
        print(f"suite_figures: {exc}", file=sys.stderr)
        return 2
    if not episodes:
        print(f"suite_figures: {args.source}: no lockstep episodes", file=sys.stderr)
        return 2
    groups = [("lockstep, all", episodes)]
    seeds = sorted({e["seed"] for e in episodes})
    groups += [(f"seed {s}", [e for e in episodes if e["seed"] == s]) for s in seeds]
    loops = [e for e in episodes if e["route"].get("no_intersections")]
    crossing = [e for e in episodes if e not in loops]
    groups += [("loop maps", loops), ("intersection maps", crossing)]
    for name, group in groups:
        if group:
            print(_row(name, headline(group)))
    for kind, lane in lane_by_tile(episodes).items():
        heading = "-" if lane["heading_median_deg"] is None else f"{lane['heading_median_deg']:.1f} deg"
        print(f"lane on {kind} tiles: {100 * lane['with_estimate']:.1f} % of {lane['frames']} frames with an "
              f"estimate, heading error median {heading}")
    rows, unsplit = out_of_band(episodes)
    if rows:
        note = f" ({unsplit} episodes scored without the split left out)" if unsplit else ""
        print(f"out of band, by the planner's state{note}:")
        for side, state, share in rows:
            print(f"  {side:<7} {state:<26} {100 * share:5.2f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
