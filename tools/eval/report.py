"""An episode's pictures and a suite's runs/NAME/report.md, from recordings and their metrics alone.

Per episode (``episode_figures``), into its folder runs/NAME/episodes/<id>/:

    trajectory.png  top-down: the map's tiles, static objects, both robots' paths, lost spans, collisions
    gap.png         the true gap against the band, each tracker's distance, lost spans, intersections
    fig4.png        detected against true distance, bearing and yaw, every tracker in the same axes (Figure 4)
    fig5.png        error against true range per tracker (Figure 5)
    latency.png     frame -> lane / target / command latency, one histogram per stage
    worst.gif       a short annotated clip (tools.view.render) of the episode's worst moment

and for the suite (``write_report``) one markdown file with the summary against the project's goals,
a row per episode, the errors and a section per episode linking its pictures.

Matplotlib (Agg), OpenCV, numpy and Pillow only: no bus, no sim. The tracker colours, the visibility
rule per tracker, ``spans`` and the Figure 4 / 5 drawers are shared with benchmarks/tracker_accuracy.py
and benchmarks/tracker_figures.py, which draw the same figures from their own evaluation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Optional, Union
from urllib.parse import quote

import numpy as np

from shared import schema
from shared.contract import FOLLOW_GAP
from tools.eval import episode as episode_mod
from tools.eval.episode import Episode

# --- shared with the tracker benchmarks ----------------------------------------------------------

COLOURS = {"aruco": "tab:blue", "dolo": "tab:orange"}
# Which truth flag says a tracker could see the leader: ArUco needs the marker (in view and facing
# the camera), DOLO detects the robot. A tracker not listed: the robot in view.
VISIBLE_BY = {"aruco": "marker_visible", "dolo": "leader_visible"}
VISIBLE_LABEL = {"marker_visible": "marker visible", "leader_visible": "leader in view"}


def visible_by(tracker: str) -> str:
    return VISIBLE_BY.get(tracker, "leader_visible")


def colour(tracker: str, index: int = 0) -> str:
    return COLOURS.get(tracker, f"C{index + 2}")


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


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path, dpi: int = 90) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    _plt().close(fig)
    return path


def placeholder(path: Path, title: str, text: str) -> Path:
    """A small PNG that says what is missing, so a report's link never dangles."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 2))
    ax.axis("off")
    ax.text(0.5, 0.5, text, ha="center", va="center", fontsize=11, wrap=True)
    fig.suptitle(title)
    return _save(fig, path)


def tracking_figure(t: np.ndarray, truth: Mapping[str, np.ndarray], estimates: Mapping[str, Mapping[str, np.ndarray]],
                    path: Path, title: str, turns: list[tuple[float, str]] = (), dpi: int = 90) -> Path:
    """The paper's Figure 4: detected against true distance, bearing (and yaw, when ``truth`` has
    it) over time, every tracker in the same axes; the spans where each lost the leader (visible by
    its rule, not found) shaded in its colour, and a strip per tracker underneath with where it
    tracked, lost, and where the leader was not in view.

    ``truth``: per frame "distance_m", "bearing_rad", "leader_visible", optionally "yaw_rad",
    "marker_visible", "leader_in_intersection". ``estimates``: tracker -> "found" and the measured
    "distance_m", "bearing_rad", optionally "yaw_rad" (NaN where not found). ``turns``: (time, turn)
    labels on the intersection strip."""
    import matplotlib

    plt = _plt()
    t = np.asarray(t, float)
    n = len(t)
    if not n:
        return placeholder(path, title, "no frames with ground truth")
    names = list(estimates)
    deg = math.degrees(1.0)
    truth_seen = np.asarray(truth.get("leader_visible", np.ones(n, bool)), bool)
    panels = [("distance (m)", "distance_m", 1.0), ("bearing (°)", "bearing_rad", deg)]
    if "yaw_rad" in truth:
        panels.append(("yaw, leader vs follower (°)", "yaw_rad", deg))
    fig, axes = plt.subplots(len(panels) + 1, 1, figsize=(11, 3 + 2 * len(panels)), sharex=True,
                             gridspec_kw={"height_ratios": [3] * len(panels) + [0.6 + 0.35 * (len(names) + 2)]})

    def lost_of(name: str) -> np.ndarray:
        est = estimates[name]
        rule = np.asarray(truth.get(visible_by(name), truth_seen), bool)
        return rule & ~np.asarray(est["found"], bool)

    for ax, (label, key, scale) in zip(axes, panels):
        values = np.asarray(truth[key], float) * scale
        ax.plot(t, np.where(truth_seen, values, np.nan), color="k", linewidth=1.2, label="truth (leader in view)")
        ax.plot(t, np.where(truth_seen, np.nan, values), color="k", linewidth=0.8, linestyle=":",
                label="truth (leader not in view)")
        for k, name in enumerate(names):
            c = colour(name, k)
            est = estimates[name]
            if key in est:
                measured = np.where(np.asarray(est["found"], bool), np.asarray(est[key], float) * scale, np.nan)
                ax.plot(t, measured, linestyle="none", marker=".", markersize=2.5, color=c, label=name)
            for s0, w in spans(t, lost_of(name)):
                ax.axvspan(s0, s0 + w, color=c, alpha=0.13, linewidth=0)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7, ncol=2 + len(names), markerscale=3)
    strip = axes[-1]
    lanes = []
    if "leader_in_intersection" in truth:
        lanes.append(("leader in intersection", [(np.asarray(truth["leader_in_intersection"], bool), "0.6")]))
    for k, name in enumerate(names):
        c = colour(name, k)
        rule = VISIBLE_LABEL[visible_by(name)]
        lanes.append((f"{name}: found / lost\n(lost: {rule})",
                      [(np.asarray(estimates[name]["found"], bool), matplotlib.colors.to_rgba(c, 0.3)),
                       (lost_of(name), c)]))
    lanes.append(("leader not in view", [(~truth_seen, "0.8")]))
    for y, (_, parts) in enumerate(lanes):
        for mask, c in parts:
            strip.broken_barh(spans(t, mask), (y - 0.4, 0.8), color=c, linewidth=0)
    for stamp, turn in turns:
        if turn:
            strip.annotate(turn[0], (stamp, 0), xytext=(3, 0), textcoords="offset points", fontsize=8, ha="left",
                           va="center", color="w" if "leader_in_intersection" in truth else "k", fontweight="bold")
    strip.set_yticks(range(len(lanes)), [label for label, _ in lanes], fontsize=7)
    strip.set_ylim(-0.6, len(lanes) - 0.4)
    strip.invert_yaxis()
    strip.set_xlabel("sim time (s). Strips: light = found, dark = lost (visible by the tracker's rule, not found; "
                     "shaded above too), blank = not visible by its rule", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path, dpi)


ERROR_PANELS = (("|distance error| (cm)", "distance_error_m", 100.0, "distance_cm"),
                ("|bearing error| (°)", "bearing_error_deg", 1.0, "bearing_deg"),
                ("|relative-yaw error| (°)", "yaw_error_deg", 1.0, "yaw_deg"))
DEFAULT_TOPS = {"distance_cm": 6.0, "bearing_deg": 6.0, "yaw_deg": 15.0}


def error_vs_range(by_mode: Mapping[str, Mapping[str, np.ndarray]], path: Path, title: str, max_range: float = 1.0,
                   goals: Optional[Mapping[str, float]] = None, dpi: int = 110) -> Path:
    """The paper's Figure 5: error against true range, a scatter per frame and the median per
    10 cm, one colour per tracker when there are several; the last panel is each one's
    detection rate per 10 cm.

    ``by_mode``: tracker -> arrays over the frames visible by its rule: "range" (true distance),
    "found", and the errors "distance_error_m", "bearing_error_deg", "yaw_error_deg" (NaN where
    not found or unknown). ``goals`` ("distance_cm", "bearing_deg", "yaw_deg", "detection_rate"):
    dashed lines, when given. One tracker named "" draws in the single-mode colours."""
    plt = _plt()
    goals = dict(goals or {})
    several = len(by_mode) > 1
    fig, axes = plt.subplots(len(ERROR_PANELS) + 1, 1, figsize=(7, 10), sharex=True)
    all_rng = [float(r) for d in by_mode.values() for r in np.asarray(d["range"], float)]
    edges = np.arange(0.1, max(1.5, max(all_rng) if all_rng else 1.5) + 0.1, 0.1)
    centres = (edges[:-1] + edges[1:]) / 2
    tops = [3 * goals[g] if g in goals else DEFAULT_TOPS[g] for *_, g in ERROR_PANELS]
    for k, (name, d) in enumerate(by_mode.items()):
        rng_all = np.asarray(d["range"], float)
        found_all = np.asarray(d["found"], bool)
        dot, line = (colour(name, k), colour(name, k)) if several else ("tab:blue", "tab:red")
        tag = f"{name}: " if several else ""
        for i, (ax, (_, key, scale, _)) in enumerate(zip(axes, ERROR_PANELS)):
            err_all = np.abs(np.asarray(d.get(key, np.full(len(rng_all), np.nan)), float)) * scale
            ok = found_all & np.isfinite(err_all)
            rng, err = rng_all[ok], err_all[ok]
            ax.scatter(rng, err, s=3 if several else 4, alpha=0.25 if several else 0.35, color=dot,
                       label=f"{tag}frame")
            medians = [np.median(err[(rng >= a) & (rng < b)]) if np.any((rng >= a) & (rng < b)) else np.nan
                       for a, b in zip(edges[:-1], edges[1:])]
            ax.plot(centres, medians, color=line, marker="o", markersize=4, label=f"{tag}median per 10 cm",
                    markeredgecolor="k" if several else line, markeredgewidth=0.5)
            # Linear, cut at the 95th percentile: the few flipped yaws would squash the rest.
            if len(err):
                tops[i] = max(tops[i], float(np.percentile(err, 95)) * 1.2)
    for i, (ax, (label, _, _, goal)) in enumerate(zip(axes, ERROR_PANELS)):
        if goal in goals:
            ax.axhline(goals[goal], color="gray", linestyle="--", label="goal (median, ≤ 1 m)")
        ax.set_ylabel(label)
        ax.set_ylim(0, tops[i])
        ax.grid(alpha=0.3)
    if by_mode:
        axes[0].legend(loc="upper left", fontsize=7, ncol=2 if several else 1)
    else:
        axes[0].text(0.5, 0.5, "no tracker", transform=axes[0].transAxes, ha="center", va="center")
    width = 0.08 / max(len(by_mode), 1)
    for k, (name, d) in enumerate(by_mode.items()):
        vr, vf = np.asarray(d["range"], float), np.asarray(d["found"], bool)
        rates = [vf[(vr >= a) & (vr < b)].mean() * 100 if np.any((vr >= a) & (vr < b)) else np.nan
                 for a, b in zip(edges[:-1], edges[1:])]
        offset = (k - (len(by_mode) - 1) / 2) * width
        axes[-1].bar(centres + offset, rates, width=width, color=colour(name, k) if several else "tab:green",
                     label=f"{name} ({VISIBLE_LABEL[visible_by(name)]})" if several else None)
    if several:
        axes[-1].legend(loc="lower left", fontsize=7)
    if "detection_rate" in goals:
        axes[-1].axhline(100 * goals["detection_rate"], color="gray", linestyle="--")
    axes[-1].set_ylabel("detected (%)")
    axes[-1].set_ylim(0, 105)
    axes[-1].set_xlabel("true distance, camera to marker (m)")
    axes[-1].axvline(max_range, color="k", linewidth=0.8)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path, dpi)


# --- an episode's data for the plots ---------------------------------------------------------------


def _series(ep: Episode) -> dict:
    from tools.eval.metrics import series

    return series(ep)


def _col(s: Mapping, key: str, n: int, fill=np.nan, dtype=float) -> np.ndarray:
    """A per-frame column of the series, or ``fill`` throughout when it is missing or the wrong length."""
    value = s.get(key)
    if value is not None:
        arr = np.asarray(value, dtype=dtype)
        if len(arr) == n:
            return arr
    return np.full(n, fill, dtype=dtype)


def _xy(s: Mapping, key: str, n: int) -> np.ndarray:
    value = s.get(key)
    if value is not None:
        arr = np.asarray(value, float).reshape(-1, 2) if len(value) else np.zeros((0, 2))
        if len(arr) == n:
            return arr
    return np.full((n, 2), np.nan)


def _get(d: Optional[Mapping], *path, default=None):
    for key in path:
        if not isinstance(d, Mapping) or key not in d:
            return default
        d = d[key]
    return default if d is None else d


def route_of(m: Mapping) -> dict:
    """The metrics' route section (a dict), whatever else "route" may name."""
    route = m.get("route")
    return route if isinstance(route, Mapping) else {}


def route_name(m: Mapping, ep: Optional[Episode] = None) -> str:
    """The episode's route as the suite gave it ("LSR", "random", ...)."""
    if isinstance(m.get("route"), str):
        return m["route"]
    for key in ("route_spec", "route_name"):
        if isinstance(m.get(key), str):
            return m[key]
    spec = m.get("spec") if isinstance(m.get("spec"), Mapping) else (ep.spec if ep is not None else {})
    value = spec.get("route") if spec else None
    return "" if value is None else str(value)


def trackers_of(ep: Episode, s: Mapping) -> list[str]:
    """The trackers the series has columns for (those that published and those the spec named)."""
    named = sorted(key.split("/", 1)[1] for key in s if key.startswith("found/"))
    return named or ep.trackers


def _onsets(mask: np.ndarray) -> np.ndarray:
    mask = np.asarray(mask, bool)
    return np.flatnonzero(mask & ~np.concatenate([[False], mask[:-1]])) if len(mask) else np.zeros(0, int)


def _leave_events(ep: Episode, robot: str) -> list[tuple[float, str]]:
    return [(t.stamp, ev.turn or "?") for t in ep.truths for ev in t.events if ev.robot == robot and ev.kind == "leave"]


def _lost_spans(m: Mapping, t: np.ndarray, lost: np.ndarray) -> list[tuple[float, float]]:
    """[t0, t1] lost spans: the metrics' when they have them, else from the series."""
    given = _get(m, "following", "lost_spans")
    if given is not None:
        return [(float(a), float(b)) for a, b in given]
    return [(s0, s0 + w) for s0, w in spans(t, lost)]


def latencies_ms(ep: Episode) -> dict[str, np.ndarray]:
    """Per stage, for each frame answered: the answer's publish wall time minus the frame's (its truth's),
    as tools/eval/metrics.py's latency percentiles count them."""
    out: dict[str, np.ndarray] = {}
    tables = [("frame->lane", ep.lanes)] + [(f"frame->target/{name}", ep.targets[name]) for name in ep.trackers]
    tables.append(("frame->command", ep.commands))
    for stage, table in tables:
        values = [(msg.wall_time - truth.wall_time) * 1000.0 for truth in ep.truths
                  if (msg := table.get(truth.seq)) is not None]
        if values:
            out[stage] = np.asarray(values, float)
    return out


# --- the pictures ----------------------------------------------------------------------------------

TILE_GROUPS = (  # (legend, colour, kinds); a kind in none of them is drawn as "other"
    ("straight road", "#5b5b5b", ("straight",)),
    ("curve", "#747474", ("curve_left", "curve_right")),
    ("intersection", "#4f6d8f", ("3way_left", "3way_right", "4way")),
    ("floor", "#d8cdb4", ("floor",)),
    ("grass", "#93c47d", ("grass",)),
    ("asphalt", "#2f2f2f", ("asphalt",)),
)
OTHER_TILE = ("other", "#e8e8e8")


def _tile_style(kind: str, drivable: bool) -> tuple[str, str]:
    for label, c, kinds in TILE_GROUPS:
        if kind in kinds:
            return label, c
    return ("other road", "#8a8a8a") if drivable else OTHER_TILE


def title_of(ep: Episode, m: Mapping) -> str:
    route = route_of(m)
    agreed = route.get("turns_agreed")
    leader = len(route.get("leader_turns") or [])
    name = m.get("map") or ep.spec.get("map") or ep.map.name or "?"
    seed = m.get("seed", ep.spec.get("seed", "?"))
    turns = f"turns agreed {agreed}/{leader}" if agreed is not None else "turns agreed ?"
    return f"{m.get('id', '')}: {name}, seed {seed}, route {route_name(m, ep) or '?'}, {turns}"


def trajectory_figure(ep: Episode, s: Mapping, m: Mapping, path: Path) -> Path:
    """Top-down: tiles by kind, static objects, the leader's and follower's paths, the follower's
    lost spans in another colour, collision onsets (X), off-road onsets (triangle), the start."""
    from matplotlib.patches import Patch, Rectangle

    plt = _plt()
    t = np.asarray(s.get("t", []), float)
    n = len(t)
    ts = ep.map.tile_size_m
    if ep.map.tiles:  # the figure shaped as the map (a legend column beside it)
        cols = [int(tile.get("i", 0)) for tile in ep.map.tiles]
        rows = [int(tile.get("j", 0)) for tile in ep.map.tiles]
        aspect = (max(rows) - min(rows) + 1) / (max(cols) - min(cols) + 1)
    else:
        aspect = 1.0
    fig, ax = plt.subplots(figsize=(10, float(np.clip(7 * aspect, 3.5, 10)) + 0.6))
    xs, ys, legend = [], [], {}
    for tile in ep.map.tiles:
        i, j = int(tile.get("i", 0)), int(tile.get("j", 0))
        label, c = _tile_style(str(tile.get("kind", "")), bool(tile.get("drivable", False)))
        ax.add_patch(Rectangle((i * ts, -(j + 1) * ts), ts, ts, facecolor=c, edgecolor="white", linewidth=0.4,
                               zorder=0))
        legend.setdefault(label, c)
        xs += [i * ts, (i + 1) * ts]
        ys += [-(j + 1) * ts, -j * ts]
    handles = [Patch(facecolor=c, edgecolor="white", label=label) for label, c in legend.items()]
    if ep.map.objects:
        ox = np.array([float(o.get("x", np.nan)) for o in ep.map.objects])
        oy = np.array([float(o.get("y", np.nan)) for o in ep.map.objects])
        duck = np.array(["duck" in str(o.get("kind", "")) for o in ep.map.objects])
        if duck.any():
            handles.append(ax.scatter(ox[duck], oy[duck], s=14, marker="o", color="gold", edgecolor="k",
                                      linewidth=0.4, zorder=2, label="duckie"))
        if (~duck).any():
            handles.append(ax.scatter(ox[~duck], oy[~duck], s=14, marker="s", color="tab:brown", edgecolor="k",
                                      linewidth=0.4, zorder=2, label="static object"))
        xs += list(ox[np.isfinite(ox)])
        ys += list(oy[np.isfinite(oy)])
    leader, follower = _xy(s, "leader_xy", n), _xy(s, "follower_xy", n)
    lost = _col(s, "lost", n, False, bool)
    if n:
        handles += ax.plot(leader[:, 0], leader[:, 1], color="tab:red", linewidth=1.4, zorder=3, label="leader")
        handles += ax.plot(follower[:, 0], follower[:, 1], color="tab:green", linewidth=1.4, zorder=4,
                           label="follower")
        if lost.any():
            handles += ax.plot(np.where(lost, follower[:, 0], np.nan), np.where(lost, follower[:, 1], np.nan),
                               color="magenta", linewidth=3.0, zorder=5, label="follower, leader lost")
        handles.append(ax.scatter(follower[:1, 0], follower[:1, 1], s=70, marker="o", facecolor="none",
                                  edgecolor="tab:green", linewidth=2, zorder=6, label="start"))
        ax.scatter(leader[:1, 0], leader[:1, 1], s=70, marker="o", facecolor="none", edgecolor="tab:red",
                   linewidth=2, zorder=6)
        hits = _onsets(_col(s, "collision", n, False, bool))
        if len(hits):
            handles.append(ax.scatter(follower[hits, 0], follower[hits, 1], s=120, marker="X", color="red",
                                      edgecolor="k", linewidth=0.8, zorder=7, label="collision"))
        off = _onsets(_col(s, "off_road", n, False, bool))
        if len(off):
            handles.append(ax.scatter(follower[off, 0], follower[off, 1], s=80, marker="^", color="orange",
                                      edgecolor="k", linewidth=0.8, zorder=7, label="off road"))
        for arr in (leader, follower):
            ok = np.isfinite(arr).all(axis=1)
            xs += list(arr[ok, 0])
            ys += list(arr[ok, 1])
    if xs and ys:
        pad = 0.1
        ax.set_xlim(min(xs) - pad, max(xs) + pad)
        ax.set_ylim(min(ys) - pad, max(ys) + pad)
    else:
        ax.text(0.5, 0.5, "no map and no poses", transform=ax.transAxes, ha="center", va="center")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if handles:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_title(title_of(ep, m), fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def gap_figure(ep: Episode, s: Mapping, m: Mapping, path: Path) -> Path:
    """The true gap over time against the band, each tracker's measured distance, lost spans
    shaded, the follower's intersections (its leave events) and collision onsets as lines."""
    plt = _plt()
    t = np.asarray(s.get("t", []), float)
    n = len(t)
    if not n:
        return placeholder(path, title_of(ep, m), "no frames with ground truth")
    fig, ax = plt.subplots(figsize=(11, 4.5))
    target = _col(s, "gap_target", n, FOLLOW_GAP.target_m)
    target = np.where(np.isfinite(target), target, FOLLOW_GAP.target_m)
    band = FOLLOW_GAP.band_m
    ax.fill_between(t, target - band, target + band, color="tab:green", alpha=0.15, linewidth=0,
                    label=f"band (target ± {band:.2f} m)")
    ax.plot(t, target, color="tab:green", linewidth=0.8, linestyle="--")
    ax.plot(t, _col(s, "gap", n), color="k", linewidth=1.3, label="true gap")
    for k, name in enumerate(trackers_of(ep, s)):
        found = _col(s, f"found/{name}", n, False, bool)
        dist = _col(s, f"distance/{name}", n)
        ax.plot(t, np.where(found, dist, np.nan), linestyle="none", marker=".", markersize=2.5,
                color=colour(name, k), label=f"{name} measured")
    for i, (t0, t1) in enumerate(_lost_spans(m, t, _col(s, "lost", n, False, bool))):
        ax.axvspan(t0, t1, color="magenta", alpha=0.12, linewidth=0, label="leader lost" if i == 0 else None)
    for i, (stamp, turn) in enumerate(_leave_events(ep, "follower")):
        ax.axvline(stamp, color="tab:blue", linewidth=0.9, linestyle=":",
                   label="follower leaves an intersection" if i == 0 else None)
        ax.annotate(turn[0], (stamp, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -10),
                    textcoords="offset points", fontsize=8, color="tab:blue")
    for i, idx in enumerate(_onsets(_col(s, "collision", n, False, bool))):
        ax.axvline(t[idx], color="red", linewidth=1.2, label="collision" if i == 0 else None)
    ax.set_xlabel("sim time (s)")
    ax.set_ylabel("gap (m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=7, ncol=3)
    ax.set_title(title_of(ep, m), fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _wrap(rad: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(rad), np.cos(rad))


def _tracker_yaw(ep: Episode, name: str, seqs: np.ndarray) -> np.ndarray:
    table = ep.targets.get(name, {})
    return np.array([table[q].yaw_rad if q in table and table[q].found else np.nan for q in seqs.astype(int)], float)


def tracking_figures(ep: Episode, s: Mapping, m: Mapping, out_dir: Path) -> dict[str, Path]:
    """fig4.png and fig5.png from the series (the tracker's yaw from the episode's targets)."""
    t = np.asarray(s.get("t", []), float)
    n = len(t)
    seqs = _col(s, "seq", n, -1, int) if n else np.zeros(0, int)
    if n and (seqs < 0).all():
        seqs = np.array([tr.seq for tr in ep.truths], int)[:n]
    truth = {"distance_m": _col(s, "true_distance", n), "bearing_rad": _col(s, "true_bearing", n),
             "yaw_rad": _col(s, "true_yaw", n), "leader_visible": _col(s, "leader_visible", n, False, bool),
             "marker_visible": _col(s, "marker_visible", n, False, bool)}
    by_seq = ep.truth_by_seq()
    truth["leader_in_intersection"] = np.array([bool(by_seq[q].leader_in_intersection) if q in by_seq else False
                                                for q in seqs], bool)
    turns = [(tr.stamp, ev.turn) for tr in ep.truths for ev in tr.events
             if ev.robot == "leader" and ev.kind == "enter" and ev.turn]
    estimates, errors = {}, {}
    names = trackers_of(ep, s)
    for name in names:
        found = _col(s, f"found/{name}", n, False, bool)
        est = {"found": found, "distance_m": _col(s, f"distance/{name}", n),
               "bearing_rad": _col(s, f"bearing/{name}", n), "yaw_rad": _tracker_yaw(ep, name, seqs)}
        estimates[name] = est
        visible = truth[visible_by(name)]
        errors[name] = {
            "range": truth["distance_m"][visible], "found": found[visible],
            "distance_error_m": (est["distance_m"] - truth["distance_m"])[visible],
            "bearing_error_deg": np.degrees(_wrap(est["bearing_rad"] - truth["bearing_rad"]))[visible],
            "yaw_error_deg": np.degrees(_wrap(est["yaw_rad"] - truth["yaw_rad"]))[visible],
        }
    title = title_of(ep, m)
    names = " and ".join(names) or "no tracker"
    return {"fig4.png": tracking_figure(t, truth, estimates, out_dir / "fig4.png", f"{names}: {title}", turns=turns),
            "fig5.png": error_vs_range(errors, out_dir / "fig5.png", f"Error against range, {names}\n{title}")}


def latency_figure(ep: Episode, m: Mapping, path: Path) -> Path:
    """One histogram per stage (ms), its median and 95th percentile marked."""
    plt = _plt()
    stages = latencies_ms(ep)
    if not stages:
        return placeholder(path, title_of(ep, m), "no latency: no frame has both its truth and an answer")
    fig, axes = plt.subplots(len(stages), 1, figsize=(8, 1.0 + 1.9 * len(stages)), squeeze=False)
    for ax, (stage, values) in zip(axes[:, 0], stages.items()):
        p50, p95 = np.percentile(values, [50, 95])
        top = max(float(np.percentile(values, 99.5)) * 1.1, p95 * 1.2, 1.0)
        ax.hist(np.clip(values, None, top), bins=50, range=(min(0.0, float(values.min())), top), color="tab:blue",
                alpha=0.8)
        ax.axvline(p50, color="k", linewidth=1, label=f"p50 {p50:.1f} ms")
        ax.axvline(p95, color="tab:red", linewidth=1, linestyle="--", label=f"p95 {p95:.1f} ms")
        ax.set_title(f"{stage}: {len(values)} frames, max {values.max():.1f} ms", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("latency, publish wall time minus the frame's (ms); the last bin holds everything beyond")
    fig.suptitle(title_of(ep, m), fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


# --- the worst moment as a clip ---------------------------------------------------------------------

CLIP_BEFORE_S, CLIP_AFTER_S = 2.5, 0.8
CLIP_MAX_FRAMES = 40
CLIP_MIN_WIDTH = 320  # a narrower (half-size) frame is centred on a canvas this wide, so the caption fits
CAPTION_H = 40


@dataclass
class Moment:
    kind: str  # collision | wrong_turn | lost | min_gap
    t: float  # sim time of the moment
    reason: str  # for the clip's caption and the report
    t0: float  # the clip's span, sim time
    t1: float


def worst_moment(ep: Episode, m: Mapping, s: Mapping) -> Optional[Moment]:
    """The first collision onset, else the first wrong turn, else the longest lost span, else the
    smallest gap (after the warm-up); None for an episode without frames."""
    t = np.asarray(s.get("t", []), float)
    n = len(t)
    if not n:
        return None

    def around(at: float, kind: str, reason: str, after: float = CLIP_AFTER_S) -> Moment:
        return Moment(kind, at, reason, at - CLIP_BEFORE_S, at + after)

    hits = _onsets(_col(s, "collision", n, False, bool))
    if len(hits):
        at = float(t[hits[0]])
        what = _get(m, "safety", "collided_with", default=[{}])
        what = (what[0] or {}).get("what") if what else None
        if not what:
            by_seq = ep.truth_by_seq()
            seq = int(_col(s, "seq", n, -1, int)[hits[0]])
            what = by_seq[seq].collision_with if seq in by_seq else ""
        return around(at, "collision", f"first collision{f' (with {what})' if what else ''} at t {at:.1f} s")
    wrong = route_of(m).get("wrong_turns") or []
    if wrong:
        w = wrong[0]
        at = float(w.get("t", t[0]))
        return around(at, "wrong_turn", f"first wrong turn: intersection {w.get('index', '?')}, follower "
                                        f"{w.get('follower', '?')}, leader {w.get('leader', '?')}, at t {at:.1f} s")
    lost = _lost_spans(m, t, _col(s, "lost", n, False, bool))
    if lost:
        t0, t1 = max(lost, key=lambda span: span[1] - span[0])
        return Moment("lost", t0, f"longest lost span: {t1 - t0:.1f} s from t {t0:.1f} s", t0 - 1.0,
                      min(t1, t0 + CLIP_BEFORE_S) + 0.5)
    gap = _col(s, "gap", n)
    scored = np.isfinite(gap) & (t >= 1.0)
    if not scored.any():
        scored = np.isfinite(gap)
    if not scored.any():
        return around(float(t[0]), "min_gap", "no gap known: the start")
    i = int(np.flatnonzero(scored)[np.argmin(gap[scored])])
    return around(float(t[i]), "min_gap", f"smallest gap {gap[i]:.2f} m at t {t[i]:.1f} s", after=1.5)


def _caption(frame: np.ndarray, lines: list[str], width: int) -> np.ndarray:
    import cv2

    h, w = frame.shape[:2]
    canvas = np.zeros((CAPTION_H + h, width, 3), np.uint8)
    x = (width - w) // 2
    canvas[CAPTION_H:, x:x + w] = frame
    for k, line in enumerate(lines[:2]):
        cv2.putText(canvas, line, (6, 16 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    return canvas


def _wrap_text(text: str, width_px: int) -> list[str]:
    per_line = max(12, width_px // 8)
    words, lines, line = text.split(), [], ""
    for word in words:
        if line and len(line) + 1 + len(word) > per_line:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    return lines + ([line] if line else [])


def clip_seqs(ep: Episode, moment: Moment, max_frames: int = CLIP_MAX_FRAMES) -> list[int]:
    """The recorded frames (ep.images) for the clip: those within the moment's span, else the
    nearest in seq to the moment; at most ``max_frames``, evenly thinned."""
    if not ep.images:
        return []
    seqs = sorted(ep.images)
    chosen = [q for q in seqs if moment.t0 <= ep.images[q].stamp <= moment.t1]
    if not chosen:
        truths = ep.truths
        if truths:
            at = min(truths, key=lambda tr: abs(tr.stamp - moment.t)).seq
        else:
            at = min(seqs, key=lambda q: abs(ep.images[q].stamp - moment.t))
        chosen = sorted(sorted(seqs, key=lambda q: abs(q - at))[:min(max_frames, 10)])
    if len(chosen) > max_frames:
        pick = np.linspace(0, len(chosen) - 1, max_frames).round().astype(int)
        chosen = [chosen[i] for i in sorted(set(pick))]
    return chosen


def clip_gif(ep: Episode, moment: Moment, path: Path) -> Optional[Path]:
    """The annotated clip of ``moment`` (tools.view.render on each recorded frame with its lane,
    targets, sightings, command and truth), half size, the caption (why this moment) above; None
    when no frame was recorded."""
    import cv2
    from PIL import Image as PILImage

    from tools import view  # imports the bus module (zenoh) at its top: only when a clip is drawn

    seqs = clip_seqs(ep, moment)
    if not seqs:
        return None
    by_seq = ep.truth_by_seq()
    pictures, stamps = [], []
    for k, seq in enumerate(seqs):
        image = ep.images[seq]
        truth = by_seq.get(seq)
        command = ep.commands.get(seq) or schema.Command(seq=seq, stamp=image.stamp, linear_mps=0.0,
                                                         angular_radps=0.0, source="none recorded")
        entry = {"Image": image, "Command": command, "targets": {}, "sightings": {}}
        if seq in ep.lanes:
            entry["LaneEstimate"] = ep.lanes[seq]
        if truth is not None:
            entry["GroundTruth"] = truth
        for name, table in ep.targets.items():
            if seq in table:
                entry["targets"][name] = table[seq]
        for name, table in ep.sightings.items():
            if seq in table:
                entry["sightings"][name] = table[seq]
        wall = truth.wall_time if truth is not None else image.wall_time
        try:
            frame = view.render(entry, ep.state_at(wall))
        except Exception:  # noqa: BLE001 - a frame that does not decode is left out of the clip, not fatal
            continue
        h, w = frame.shape[:2]
        frame = cv2.resize(frame, (max(1, w // 2), max(1, h // 2)), interpolation=cv2.INTER_AREA)
        width = max(frame.shape[1], CLIP_MIN_WIDTH)
        lines = _wrap_text(f"worst moment: {moment.reason}", width) if k == 0 else \
            [_wrap_text(moment.reason, width)[0], f"t {image.stamp:.1f} s (moment at {moment.t:.1f} s)"]
        pictures.append(_caption(frame, lines, width))
        stamps.append(image.stamp)
    if not pictures:
        return None
    step = float(np.median(np.diff(stamps))) if len(stamps) > 1 else 0.2
    duration = int(min(500, max(60, 1000 * step)))
    frames = [PILImage.fromarray(cv2.cvtColor(p, cv2.COLOR_BGR2RGB)) for p in pictures]
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=duration, loop=0,
                   comment=f"worst moment: {moment.reason}".encode())
    return path


class Figures(dict):
    """File name -> path of what ``episode_figures`` wrote, with why anything is missing and the moment chosen."""

    def __init__(self):
        super().__init__()
        self.notes: list[str] = []  # e.g. the clip skipped, and why
        self.failed: dict[str, str] = {}  # file name -> the error that stopped it
        self.moment: Optional[Moment] = None


def episode_figures(ep: Episode, metrics: Mapping, out_dir: Path) -> Figures:
    """Every picture of one episode into ``out_dir``. A picture that fails is noted in
    ``.failed`` (with its error) and the others are still drawn."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = Figures()
    try:
        s = _series(ep)
    except Exception as err:  # noqa: BLE001
        figures.failed["series"] = f"{type(err).__name__}: {err}"
        s = {}

    def draw(name: str, fn: Callable[[], object]) -> None:
        try:
            result = fn()
        except Exception as err:  # noqa: BLE001 - one broken picture must not cost the report the others
            figures.failed[name] = f"{type(err).__name__}: {err}"
            return
        if isinstance(result, Mapping):
            figures.update(result)
        elif result is not None:
            figures[name] = result

    draw("trajectory.png", lambda: trajectory_figure(ep, s, metrics, out_dir / "trajectory.png"))
    draw("gap.png", lambda: gap_figure(ep, s, metrics, out_dir / "gap.png"))
    draw("fig4.png", lambda: tracking_figures(ep, s, metrics, out_dir))
    draw("latency.png", lambda: latency_figure(ep, metrics, out_dir / "latency.png"))
    stale = out_dir / "worst.gif"
    if stale.exists():
        stale.unlink()
    if not ep.images:
        figures.notes.append("clip skipped: no camera frames were recorded")
    else:
        try:
            figures.moment = worst_moment(ep, metrics, s)
        except Exception as err:  # noqa: BLE001
            figures.failed["worst.gif"] = f"{type(err).__name__}: {err}"
        if figures.moment is None and "worst.gif" not in figures.failed:
            figures.notes.append("clip skipped: no frames with ground truth")
        elif figures.moment is not None:
            draw("worst.gif", lambda: clip_gif(ep, figures.moment, stale))
            if "worst.gif" not in figures and "worst.gif" not in figures.failed:
                figures.notes.append("clip skipped: no recorded frame could be drawn")
    return figures


# --- the suite's report ---------------------------------------------------------------------------

GOALS = {"completed": 0.90, "turns_agreed": 0.95, "in_band": 0.85}
PICTURES = (("trajectory.png", "trajectory"), ("gap.png", "gap"), ("fig4.png", "Figure 4 (tracking over time)"),
            ("fig5.png", "Figure 5 (error vs range)"), ("latency.png", "latency"))

EpisodeSource = Union[Mapping[str, Episode], Callable[[str], Optional[Episode]], None]


def _f(value, digits: int = 2, scale: float = 1.0, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value * scale:.{digits}f}{unit}"


def _share(num, den) -> str:
    if num is None or not den:
        return f"{num if num is not None else '–'}/{den if den is not None else '–'}"
    return f"{num}/{den} ({100 * num / den:.0f} %)"


def _goal(value: Optional[float], goal: float) -> str:
    if value is None:
        return f"≥ {100 * goal:.0f} % –"
    return f"≥ {100 * goal:.0f} % {'✓' if value >= goal else '✗'}"


def _ratio(num, den) -> Optional[float]:
    return num / den if num is not None and den else None


def summary_table(summary: Mapping) -> list[str]:
    s = summary
    runs = (s.get("episodes") or 0) - (s.get("errors") or 0)
    completed = _ratio(s.get("completed"), s.get("with_route"))
    agreed = _ratio(s.get("turns_agreed"), s.get("leader_turns"))
    in_band = s.get("in_band_mean")
    rows = [
        ("episodes", f"{s.get('episodes', '–')} ({s.get('errors', 0)} failed to run)", ""),
        ("completed (of episodes with a route through intersections)",
         _share(s.get("completed"), s.get("with_route")), _goal(completed, GOALS["completed"])),
        ("turns agreed (of the leader's)", _share(s.get("turns_agreed"), s.get("leader_turns")),
         _goal(agreed, GOALS["turns_agreed"])),
        ("same tiles as the leader", _share(s.get("same_tiles"), runs), ""),
        ("gap in band, mean over episodes", _f(in_band, 1, 100, " %"),
         _goal(in_band, GOALS["in_band"])),
        ("gap RMSE, mean", _f(s.get("gap_rmse_mean_m"), 3, unit=" m"), ""),
        ("collisions", str(s.get("collisions", "–")), ""),
        ("off-road", str(s.get("off_road", "–")), ""),
        ("leader lost, total", _f(s.get("lost_s_total"), 1, unit=" s"), ""),
        ("survival, total", _f(s.get("survival_s_total"), 1, unit=" s"), ""),
        ("distance driven, total", _f(s.get("distance_m_total"), 1, unit=" m"), ""),
        ("centre deviation, median over episodes", _f(s.get("centre_deviation_median_m"), 1, 100, " cm"), ""),
    ]
    for stage, lat in (s.get("latency") or {}).items():
        rows.append((f"latency {stage}, p50 / p95", f"{_f(_get(lat, 'p50_ms'), 1)} / {_f(_get(lat, 'p95_ms'), 1)} ms",
                     ""))
    rows.append(("wall time, total", _f(s.get("wall_s_total"), 0, unit=" s"), ""))
    return ["| metric | value | goal |", "|---|---|---|"] + [f"| {a} | {b} | {c} |" for a, b, c in rows]


EPISODE_HEADER = ("| episode | map | seed | route | intersections (follower/leader) | turns agreed | same tiles "
                  "| collisions | off-road | min gap (m) | in band | gap RMSE (m) | lost (s) "
                  "| centre dev. median (cm) | frame→command p50/p95 (ms) | wall (s) |")


def episode_row(m: Mapping) -> str:
    route = route_of(m)
    leader = len(route.get("leader_turns") or [])
    same = route.get("same_tiles")
    cmd = _get(m, "latency", "stages", "frame->command", default={})
    cells = [
        f"[{m.get('id', '?')}](#{_anchor(str(m.get('id', '')))})", str(m.get("map", "–")), str(m.get("seed", "–")),
        route_name(m) or "–",
        f"{route.get('follower_intersections', '–')}/{route.get('leader_intersections', '–')}",
        f"{route.get('turns_agreed', '–')}/{leader}",
        "–" if same is None else ("yes" if same else "no"),
        str(_get(m, "safety", "collisions", default="–")), str(_get(m, "safety", "off_road", default="–")),
        _f(_get(m, "safety", "min_gap_m"), 2), _f(_get(m, "following", "in_band"), 0, 100, " %"),
        _f(_get(m, "following", "gap_error_rmse_m"), 3), _f(_get(m, "following", "lost_s"), 1),
        _f(_get(m, "lane", "centre_deviation_median_m"), 1, 100),
        f"{_f(_get(cmd, 'p50_ms'), 0)}/{_f(_get(cmd, 'p95_ms'), 0)}", _f(m.get("wall_s"), 0),
    ]
    return "| " + " | ".join(cells) + " |"


def _anchor(text: str) -> str:
    """GitHub's heading anchor for a heading of ``text`` alone."""
    return "".join(c for c in text.lower().replace(" ", "-") if c.isalnum() or c in "-_")


def _link(episode_id: str, name: str) -> str:
    return quote(f"episodes/{episode_id}/{name}")


def _loader(run_dir: Path, episodes: EpisodeSource) -> Callable[[str], Optional[Episode]]:
    if isinstance(episodes, Mapping):
        return episodes.get
    if callable(episodes):
        return episodes

    def load(episode_id: str) -> Optional[Episode]:
        folder = run_dir / "episodes" / episode_id
        return episode_mod.load(folder) if (folder / episode_mod.RECORDING).exists() else None

    return load


def episode_section(m: Mapping, figures: Optional[Figures], note: str = "") -> list[str]:
    eid = str(m.get("id", "?"))
    route, safety = route_of(m), m.get("safety") or {}
    facts = [f"{m.get('map', '?')}, seed {m.get('seed', '?')}, route {route_name(m) or '?'}"]
    if route:
        facts.append(f"turns follower {' '.join(route.get('follower_turns') or []) or '-'} | "
                     f"leader {' '.join(route.get('leader_turns') or []) or '-'}")
    lines = [f"### {eid}", "", "; ".join(facts) + ".", ""]
    bullets = []
    for w in route.get("wrong_turns") or []:
        bullets.append(f"wrong turn at intersection {w.get('index')}: follower {w.get('follower')}, leader "
                       f"{w.get('leader')} (t {_f(w.get('t'), 1)} s)")
    div = route.get("tile_divergence")
    if div:
        bullets.append(f"left the leader's tiles at step {div.get('index')}: follower {div.get('follower')}, "
                       f"leader {div.get('leader')} (t {_f(div.get('t'), 1)} s)")
    for c in safety.get("collided_with") or []:
        bullets.append(f"collision at t {_f(c.get('t'), 1)} s on tile {c.get('tile')}: {c.get('what')}")
    if note:
        bullets.append(note)
    if figures is not None:
        bullets += [f"{name} could not be drawn: {error}" for name, error in figures.failed.items()]
        bullets += list(figures.notes)
    if bullets:
        lines += [f"- {b}" for b in bullets] + [""]
    if figures is None:
        return lines
    links = [f"[{label}]({_link(eid, name)})" for name, label in PICTURES if name in figures]
    if links:
        lines += [" · ".join(links), ""]
    if "trajectory.png" in figures:
        lines += [f"![trajectory of {eid}]({_link(eid, 'trajectory.png')})", ""]
    if "worst.gif" in figures:
        why = figures.moment.reason if figures.moment else "see the clip"
        lines += [f"Worst moment: {why}.", "", f"![worst moment of {eid}]({_link(eid, 'worst.gif')})", ""]
    return lines


def _moment_of_gif(path: Path) -> Optional[Moment]:
    """The moment a clip already drawn was chosen for, from the reason its GIF comment keeps."""
    from PIL import Image as PILImage

    try:
        with PILImage.open(path) as im:
            text = im.info.get("comment", b"")
    except OSError:
        return None
    text = text.decode(errors="replace") if isinstance(text, bytes) else str(text)
    reason = text.removeprefix("worst moment: ").strip()
    return Moment("", math.nan, reason, math.nan, math.nan) if reason else None


def write_report(run_dir: Path, suite_name: str, metrics: Mapping, episodes: EpisodeSource = None,
                 figures: bool = True) -> Path:
    """runs/NAME/report.md: the suite against its goals, a row per episode, the errors and a
    section per episode with its pictures (drawn here, into episodes/<id>/, one episode loaded at a
    time). ``episodes``: id -> Episode, or a loader (id -> Episode or None); by default each
    episode's folder under ``run_dir``. ``figures`` False links only pictures already there."""
    run_dir = Path(run_dir)
    eps = list(metrics.get("episodes") or [])
    ok = [m for m in eps if not m.get("error")]
    failed = [m for m in eps if m.get("error")]
    lines = [f"# {suite_name}", ""]
    if metrics.get("suite_file"):
        lines += [f"Suite file: `{metrics['suite_file']}`. {len(eps)} episodes, {len(failed)} failed to run.", ""]
    lines += ["## Summary", "", *summary_table(metrics.get("summary") or {}), ""]
    lines += ["## Episodes", "", EPISODE_HEADER, "|" + "---|" * EPISODE_HEADER.count(" | ") + "---|"]
    lines += [episode_row(m) for m in ok]
    lines.append("")
    if failed:
        lines += ["## Errors", ""]
        lines += [f"- **{m.get('id', '?')}** ({m.get('map', '?')}, seed {m.get('seed', '?')}): {m['error']}"
                  for m in failed]
        lines.append("")
    lines += ["## Per episode", ""]
    load = _loader(run_dir, episodes)
    for m in ok:
        eid = str(m.get("id", "?"))
        out_dir = run_dir / "episodes" / eid
        note, figs = "", None
        if figures:
            try:
                ep = load(eid)
            except Exception as err:  # noqa: BLE001 - a recording that does not read is reported, not fatal
                ep, note = None, f"recording not read: {type(err).__name__}: {err}"
            if ep is None:
                note = note or "no recording: pictures not drawn"
            else:
                figs = episode_figures(ep, m, out_dir)
            del ep
        else:
            figs = Figures()
            for name in [p for p, _ in PICTURES] + ["worst.gif"]:
                if (out_dir / name).exists():
                    figs[name] = out_dir / name
            if "worst.gif" in figs:
                figs.moment = _moment_of_gif(figs["worst.gif"])
        lines += episode_section(m, figs, note)
    path = run_dir / "report.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path
