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
import math
import sys
from pathlib import Path
from typing import Optional

import numpy as np

from benchmarks import tracker_accuracy as ta
from services.tracker.node import DEFAULTS
from shared import params as params_mod


def spans(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """(start, width) of each run of True in ``mask`` over the frame times ``t``; a frame covers
    the time to the next one (the median step for the last)."""
    if not len(t):
        return []
    step = float(np.median(np.diff(t))) if len(t) > 1 else 1 / 30
    out, start = [], None
    for i, on in enumerate(mask):
        if on and start is None:
            start = i
        if start is not None and (not on or i == len(mask) - 1):
            end = i if not on else i + 1
            t_end = t[end] if end < len(t) else t[-1] + step
            out.append((float(t[start]), float(t_end - t[start])))
            start = None
    return out


def figure4(rows: dict[str, list[ta.Row]], path: Path, title: str, start: Optional[float] = None,
            end: Optional[float] = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(rows)
    first = rows[names[0]]
    t = np.array([r.stamp for r in first])
    keep = np.ones(len(t), bool)
    if start is not None:
        keep &= t >= start
    if end is not None:
        keep &= t <= end
    idx = np.flatnonzero(keep)
    t = t[idx]
    truth_seen = np.array([first[i].leader_visible for i in idx])
    panels = [("distance (m)", "distance_m", "est_distance_m", 1.0),
              ("bearing (°)", "bearing_rad", "est_bearing_rad", math.degrees(1.0)),
              ("yaw, leader vs follower (°)", "yaw_rad", "est_yaw_rad", math.degrees(1.0))]
    fig, axes = plt.subplots(4, 1, figsize=(11, 9), sharex=True,
                             gridspec_kw={"height_ratios": [3, 3, 3, 0.6 + 0.35 * (len(names) + 2)]})
    for ax, (label, true_attr, est_attr, scale) in zip(axes, panels):
        truth = np.array([getattr(first[i], true_attr) * scale for i in idx])
        ax.plot(t, np.where(truth_seen, truth, np.nan), color="k", linewidth=1.2, label="truth (leader in view)")
        ax.plot(t, np.where(truth_seen, np.nan, truth), color="k", linewidth=0.8, linestyle=":",
                label="truth (leader not in view)")
        for k, name in enumerate(names):
            c = ta.colour(name, k)
            est = np.array([np.nan if getattr(rows[name][i], est_attr) is None
                            else getattr(rows[name][i], est_attr) * scale for i in idx])
            ax.plot(t, est, linestyle="none", marker=".", markersize=2.5, color=c, label=f"{name}")
            lost = np.array([rows[name][i].visible and not rows[name][i].found for i in idx])
            for s0, w in spans(t, lost):
                ax.axvspan(s0, s0 + w, color=c, alpha=0.13, linewidth=0)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7, ncol=2 + len(names), markerscale=3)
    # Per mode where it tracked (light) and lost (full colour) the leader; where the leader was not
    # in view; the leader's intersections, with its turn.
    strip = axes[-1]
    lanes = [("leader in intersection", [(np.array([first[i].leader_in_intersection for i in idx]), "0.6")])]
    for k, name in enumerate(names):
        r = [rows[name][i] for i in idx]
        c = ta.colour(name, k)
        rule = ta.VISIBLE_LABEL[ta.visible_by(name)]
        lanes.append((f"{name}: found / lost\n(lost: {rule})",
                      [(np.array([x.found for x in r]), matplotlib.colors.to_rgba(c, 0.3)),
                       (np.array([x.visible and not x.found for x in r]), c)]))
    lanes.append(("leader not in view", [(~truth_seen, "0.8")]))
    for y, (_, parts) in enumerate(lanes):
        for mask, c in parts:
            strip.broken_barh(spans(t, mask), (y - 0.4, 0.8), color=c, linewidth=0)
    for i in idx:
        if first[i].leader_turn:
            strip.annotate(first[i].leader_turn[0], (first[i].stamp, 0), xytext=(3, 0), textcoords="offset points",
                           fontsize=8, ha="left", va="center", color="w", fontweight="bold")
    strip.set_yticks(range(len(lanes)), [label for label, _ in lanes], fontsize=7)
    strip.set_ylim(-0.6, len(lanes) - 0.4)
    strip.invert_yaxis()
    strip.set_xlabel("sim time (s). Strips: light = found, dark = lost (visible by the mode's rule, not found; "
                     "shaded above too), blank = not visible by its rule", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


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
