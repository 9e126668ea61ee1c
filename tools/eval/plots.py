"""The eval's plots: what the tracker benchmarks share with it, and an episode's pictures.

Shared with benchmarks/tracker_accuracy.py and benchmarks/tracker_figures.py, which draw the same
figures from their own evaluation: the tracker colours, the visibility rule per tracker, ``spans``
and the Figure 4 / 5 drawers (``tracking_figure``, ``error_vs_range``).

An episode's pictures, from its recording (an Episode), its series (tools/eval/metrics.py's
``series``) and its metrics:

    trajectory.png  top-down: the map's tiles, static objects, both robots' paths, lost spans, collisions
    gap.png         the true gap against the band, each tracker's distance, lost spans, intersections
    fig4.png        detected against true distance, bearing and yaw, every tracker in the same axes (Figure 4)
    fig5.png        error against true range per tracker (Figure 5)
    latency.png     frame -> lane / target / command latency, one histogram per stage

Matplotlib (Agg) and numpy only: no bus, no sim.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Optional

import numpy as np

from shared.contract import FOLLOW_GAP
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


def column(s: Mapping, key: str, n: int, fill=np.nan, dtype=float) -> np.ndarray:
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


def get_in(d: Optional[Mapping], *path, default=None):
    """``d[path[0]][path[1]]...``, or ``default`` where a key is missing or the value is None."""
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


def onsets(mask: np.ndarray) -> np.ndarray:
    mask = np.asarray(mask, bool)
    return np.flatnonzero(mask & ~np.concatenate([[False], mask[:-1]])) if len(mask) else np.zeros(0, int)


def _leave_events(ep: Episode, robot: str) -> list[tuple[float, str]]:
    return [(t.stamp, ev.turn or "?") for t in ep.truths for ev in t.events if ev.robot == robot and ev.kind == "leave"]


def lost_spans(m: Mapping, t: np.ndarray, lost: np.ndarray) -> list[tuple[float, float]]:
    """[t0, t1] lost spans: the metrics' when they have them, else from the series."""
    given = get_in(m, "following", "lost_spans")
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
    lost = column(s, "lost", n, False, bool)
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
        hits = onsets(column(s, "collision", n, False, bool))
        if len(hits):
            handles.append(ax.scatter(follower[hits, 0], follower[hits, 1], s=120, marker="X", color="red",
                                      edgecolor="k", linewidth=0.8, zorder=7, label="collision"))
        off = onsets(column(s, "off_road", n, False, bool))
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
    target = column(s, "gap_target", n, FOLLOW_GAP.target_m)
    target = np.where(np.isfinite(target), target, FOLLOW_GAP.target_m)
    band = FOLLOW_GAP.band_m
    ax.fill_between(t, target - band, target + band, color="tab:green", alpha=0.15, linewidth=0,
                    label=f"band (target ± {band:.2f} m)")
    ax.plot(t, target, color="tab:green", linewidth=0.8, linestyle="--")
    ax.plot(t, column(s, "gap", n), color="k", linewidth=1.3, label="true gap")
    for k, name in enumerate(trackers_of(ep, s)):
        found = column(s, f"found/{name}", n, False, bool)
        dist = column(s, f"distance/{name}", n)
        ax.plot(t, np.where(found, dist, np.nan), linestyle="none", marker=".", markersize=2.5,
                color=colour(name, k), label=f"{name} measured")
    for i, (t0, t1) in enumerate(lost_spans(m, t, column(s, "lost", n, False, bool))):
        ax.axvspan(t0, t1, color="magenta", alpha=0.12, linewidth=0, label="leader lost" if i == 0 else None)
    for i, (stamp, turn) in enumerate(_leave_events(ep, "follower")):
        ax.axvline(stamp, color="tab:blue", linewidth=0.9, linestyle=":",
                   label="follower leaves an intersection" if i == 0 else None)
        ax.annotate(turn[0], (stamp, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -10),
                    textcoords="offset points", fontsize=8, color="tab:blue")
    for i, idx in enumerate(onsets(column(s, "collision", n, False, bool))):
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
    seqs = column(s, "seq", n, -1, int) if n else np.zeros(0, int)
    if n and (seqs < 0).all():
        seqs = np.array([tr.seq for tr in ep.truths], int)[:n]
    truth = {"distance_m": column(s, "true_distance", n), "bearing_rad": column(s, "true_bearing", n),
             "yaw_rad": column(s, "true_yaw", n), "leader_visible": column(s, "leader_visible", n, False, bool),
             "marker_visible": column(s, "marker_visible", n, False, bool)}
    by_seq = ep.truth_by_seq()
    truth["leader_in_intersection"] = np.array([bool(by_seq[q].leader_in_intersection) if q in by_seq else False
                                                for q in seqs], bool)
    turns = [(tr.stamp, ev.turn) for tr in ep.truths for ev in tr.events
             if ev.robot == "leader" and ev.kind == "enter" and ev.turn]
    estimates, errors = {}, {}
    names = trackers_of(ep, s)
    for name in names:
        found = column(s, f"found/{name}", n, False, bool)
        est = {"found": found, "distance_m": column(s, f"distance/{name}", n),
               "bearing_rad": column(s, f"bearing/{name}", n), "yaw_rad": _tracker_yaw(ep, name, seqs)}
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
