"""The paper's Figures 4 and 5 for our trackers, over one recorded episode.

    .venv/bin/python -m benchmarks.tracker_figures runs/trk_long/ETH_small_intersect_s2.dfrec \\
        --modes aruco,dolo --out docs/

Figure 4 (``fig4_tracking.png``): detected against true distance, bearing and yaw over time,
every mode in the same plot, the spans where each mode lost the leader (its own visibility
rule held, it found nothing) shaded in its colour, and a strip per mode underneath with where
it tracked, lost, and where the leader was not visible to it; the leader's intersections are
marked. Figure 5 (``fig5_error_vs_range.png``): error against range for every mode, the
accuracy benchmark's plot on this episode's frames.

The evaluation is benchmarks/tracker_accuracy.py's ``evaluate_modes``: the same frames for
every mode, in order, each mode with its own history. ``--start``/``--end`` (seconds of sim
time) crop Figure 4 only; Figure 5 and the printed table use the whole episode.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Optional

import numpy as np

from benchmarks import tracker_accuracy as ta
from services.tracker.node import DEFAULTS
from shared import params as params_mod
from tools.eval.plots import tracking_figure


def figure4(rows: dict[str, list[ta.Row]], path: Path, title: str, start: Optional[float] = None,
            end: Optional[float] = None) -> None:
    """Figure 4 over the frames from ``start`` to ``end``: tools/eval/plots.py's ``tracking_figure``
    on the rows' truth and each mode's estimates."""
    names = list(rows)
    first = rows[names[0]]
    t = np.array([r.stamp for r in first])
    keep = np.ones(len(t), bool)
    if start is not None:
        keep &= t >= start
    if end is not None:
        keep &= t <= end
    idx = np.flatnonzero(keep)

    def column(mode_rows: list[ta.Row], attr: str, dtype=float) -> np.ndarray:
        values = [getattr(mode_rows[i], attr) for i in idx]
        if dtype is float:
            values = [np.nan if v is None else v for v in values]
        return np.array(values, dtype=dtype)

    truth = {"distance_m": column(first, "distance_m"), "bearing_rad": column(first, "bearing_rad"),
             "yaw_rad": column(first, "yaw_rad"), "leader_visible": column(first, "leader_visible", bool),
             "marker_visible": column(first, "marker_visible", bool),
             "leader_in_intersection": column(first, "leader_in_intersection", bool)}
    estimates = {name: {"found": column(rows[name], "found", bool),
                        "distance_m": column(rows[name], "est_distance_m"),
                        "bearing_rad": column(rows[name], "est_bearing_rad"),
                        "yaw_rad": column(rows[name], "est_yaw_rad")} for name in names}
    turns = [(first[i].stamp, first[i].leader_turn) for i in idx if first[i].leader_turn]
    tracking_figure(t[idx], truth, estimates, path, title, turns=turns)


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("recording", type=Path, help="one episode (.dfrec with camera frames and sim truth)")
    parser.add_argument("--out", type=Path, default=Path("docs"), help="folder for the two PNGs (default docs/)")
    parser.add_argument("--start", type=float, default=None, help="Figure 4 from this sim time (s)")
    parser.add_argument("--end", type=float, default=None, help="Figure 4 up to this sim time (s)")
    parser.add_argument("--markdown", type=Path, default=None, help="also write the episode's side-by-side table")
    ta.add_mode_arguments(parser, flag="--modes")
    parser.set_defaults(modes=["aruco", "dolo"])
    args = parser.parse_args(argv)
    try:
        setups = ta.setups_for(args.modes, params_mod.load_params(DEFAULTS, args.params, args.set), args)
    except ValueError as err:
        parser.error(str(err))
    rows, frames = ta.evaluate_modes([args.recording], setups, timing_frames=0)
    first = rows[args.modes[0]]
    if not first:
        print(f"{args.recording}: no frames with ground truth", file=sys.stderr)
        return 2
    turns = "".join(r.leader_turn[0] for r in first if r.leader_turn)
    names = " and ".join(args.modes)
    episode = f"{args.recording.stem}: {len(first)} frames, {first[-1].stamp - first[0].stamp:.0f} s"
    if turns:
        episode += f", leader's turns {turns}"
    figure4(rows, args.out / "fig4_tracking.png", f"{names} on {episode}", args.start, args.end)
    ta.plot(rows, args.out / "fig5_error_vs_range.png", f"Error against range, {names}\n{episode}")
    ms = {n: [("mean in the evaluation pass", float(np.mean([r.processing_ms for r in rows[n]])))] for n in rows}
    table = ta.compare_markdown(rows, ms, {n: g for n, (_, g) in setups.items()})
    print(table)
    if args.markdown:
        args.markdown.write_text(table)
    print(f"wrote {args.out / 'fig4_tracking.png'} and {args.out / 'fig5_error_vs_range.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
