"""An episode's pictures and a suite's runs/NAME/report.md, from recordings and their metrics alone.

Per episode (``episode_figures``), into its folder runs/NAME/episodes/<id>/: trajectory.png,
gap.png, fig4.png, fig5.png and latency.png (tools/eval/plots.py) and worst.gif, a short annotated
clip of the episode's worst moment (tools/eval/clip.py);

and for the suite (``write_report``) one markdown file with the summary against the project's goals,
a row per episode, the errors and a section per episode linking its pictures.

No bus, no sim.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Callable, Mapping, Optional, Union
from urllib.parse import quote

from tools.eval import episode as episode_mod
from tools.eval import plots
from tools.eval.clip import Moment, clip_gif, moment_of_gif, worst_moment
from tools.eval.episode import Episode
from tools.eval.metrics import series
from tools.eval.plots import get_in, route_name, route_of

# --- an episode's pictures ------------------------------------------------------------------------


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
        s = series(ep)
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

    draw("trajectory.png", lambda: plots.trajectory_figure(ep, s, metrics, out_dir / "trajectory.png"))
    draw("gap.png", lambda: plots.gap_figure(ep, s, metrics, out_dir / "gap.png"))
    draw("fig4.png", lambda: plots.tracking_figures(ep, s, metrics, out_dir))
    draw("latency.png", lambda: plots.latency_figure(ep, metrics, out_dir / "latency.png"))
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
        ("turns guessed at the line (no sign of the leader's)",
         "– (not counted in these recordings)" if s.get("guesses") is None else str(s["guesses"]), ""),
        ("gap in band, mean over episodes", _f(in_band, 1, 100, " %"),
         _goal(in_band, GOALS["in_band"])),
        ("... nearer than the band / farther, mean", f"{_f(s.get('below_band_mean'), 1, 100, ' %')} / "
         f"{_f(s.get('above_band_mean'), 1, 100, ' %')}", ""),
        # Without stop-and-go the follower comes to rest about once per leader stop (behind it) and once per
        # stop line of its own (the rules' stop, where the suite asks for one).
        ("stops: the follower's / the leader's + the follower's intersections",
         f"{s.get('follower_stops_total', '–')} / {s.get('leader_stops_total', '–')} + "
         f"{s.get('follower_intersections_total', '–')}", ""),
        ("gap RMSE, mean", _f(s.get("gap_rmse_mean_m"), 3, unit=" m"), ""),
        ("collisions", str(s.get("collisions", "–")), ""),
        ("off-road", str(s.get("off_road", "–")), ""),
        ("leader lost, total", _f(s.get("lost_s_total"), 1, unit=" s"), ""),
        ("survival, total", _f(s.get("survival_s_total"), 1, unit=" s"), ""),
        ("distance driven, total", _f(s.get("distance_m_total"), 1, unit=" m"), ""),
        ("centre deviation, median over episodes", _f(s.get("centre_deviation_median_m"), 1, 100, " cm"), ""),
        ("a wheel over a lane line, share of the time", _f(_ratio(s.get("over_line_s_total"),
                                                                 s.get("sim_time_s_total")), 1, 100, " %"), ""),
        ("in the oncoming lane, share of the time", _f(_ratio(s.get("oncoming_lane_s_total"),
                                                             s.get("sim_time_s_total")), 1, 100, " %"), ""),
    ]
    rows.append(("frames per wall second (the sim's rate kept?), median", _f(s.get("frame_rate_hz_median"), 1), ""))
    frames = s.get("frames_total")
    for stage, count in (s.get("dropped_total") or {}).items():
        rows.append((f"frames dropped, {stage}", _share(count, frames), ""))
    for stage, lat in (s.get("latency") or {}).items():
        rows.append((f"latency {stage}, p50 / p95",
                     f"{_f(get_in(lat, 'p50_ms'), 1)} / {_f(get_in(lat, 'p95_ms'), 1)} ms", ""))
    rows.append(("wall time, total", _f(s.get("wall_s_total"), 0, unit=" s"), ""))
    return ["| metric | value | goal |", "|---|---|---|"] + [f"| {a} | {b} | {c} |" for a, b, c in rows]


EPISODE_HEADER = ("| episode | map | seed | route | intersections (follower/leader) | turns agreed | same tiles "
                  "| collisions | off-road | min gap (m) | in band | gap RMSE (m) | lost (s) "
                  "| centre dev. median (cm) | frame→command p50/p95 (ms) | wall (s) |")


def episode_row(m: Mapping) -> str:
    route = route_of(m)
    leader = len(route.get("leader_turns") or [])
    same = route.get("same_tiles")
    cmd = get_in(m, "latency", "stages", "frame->command", default={})
    cells = [
        f"[{m.get('id', '?')}](#{_anchor(str(m.get('id', '')))})", str(m.get("map", "–")), str(m.get("seed", "–")),
        route_name(m) or "–",
        f"{route.get('follower_intersections', '–')}/{route.get('leader_intersections', '–')}",
        f"{route.get('turns_agreed', '–')}/{leader}",
        "–" if same is None else ("yes" if same else "no"),
        str(get_in(m, "safety", "collisions", default="–")), str(get_in(m, "safety", "off_road", default="–")),
        _f(get_in(m, "safety", "min_gap_m"), 2), _f(get_in(m, "following", "in_band"), 0, 100, " %"),
        _f(get_in(m, "following", "gap_error_rmse_m"), 3), _f(get_in(m, "following", "lost_s"), 1),
        _f(get_in(m, "lane", "centre_deviation_median_m"), 1, 100),
        f"{_f(get_in(cmd, 'p50_ms'), 0)}/{_f(get_in(cmd, 'p95_ms'), 0)}", _f(m.get("wall_s"), 0),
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
        return episode_mod.load(folder) if episode_mod.recording_file(folder).exists() else None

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


def write_report(run_dir: Path, suite_name: str, metrics: Mapping, episodes: EpisodeSource = None,
                 figures: bool = True, note: str = "") -> Path:
    """runs/NAME/report.md: the suite against its goals, a row per episode, the errors and a
    section per episode with its pictures (drawn here, into episodes/<id>/, one episode loaded at a
    time). ``episodes``: id -> Episode, or a loader (id -> Episode or None); by default each
    episode's folder under ``run_dir``. ``figures`` False links only pictures already there. ``note``: a
    paragraph under the title."""
    run_dir = Path(run_dir)
    eps = list(metrics.get("episodes") or [])
    ok = [m for m in eps if not m.get("error")]
    failed = [m for m in eps if m.get("error")]
    lines = [f"# {suite_name}", ""]
    if note:
        lines += [note, ""]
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
                figs.moment = moment_of_gif(figs["worst.gif"])
        lines += episode_section(m, figs, note)
    path = run_dir / "report.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path


def badness(m: Mapping) -> tuple:
    """Sort key, worst episode first: failed to run, collisions, wrong turns, off the leader's tiles, least in band."""
    if m.get("error"):
        return (0,)
    route = route_of(m)
    return (1, -int(get_in(m, "safety", "collisions", default=0) or 0), -len(route.get("wrong_turns") or []),
            bool(route.get("same_tiles")), get_in(m, "following", "in_band", default=0.0) or 0.0)


def publish(run_dir: Path, dest: Path, pictures: int = 3, rerun: str = "") -> Path:
    """A run's report for the repository: metrics.json and report.md with the pictures of the ``pictures``
    worst episodes only (every episode's pictures are megabytes; the run folder keeps them all).
    ``rerun``: the command that makes the run, said under the title."""
    run_dir, dest = Path(run_dir), Path(dest)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    if dest.exists():
        shutil.rmtree(dest / "episodes", ignore_errors=True)
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "metrics.json").write_text(json.dumps(metrics, indent=1))
    shown = [m for m in sorted(metrics.get("episodes") or [], key=badness) if not m.get("error")][:pictures]
    for m in shown:
        source, target = run_dir / "episodes" / m["id"], dest / "episodes" / m["id"]
        target.mkdir(parents=True, exist_ok=True)
        for name in [p for p, _ in PICTURES] + ["worst.gif"]:
            if (source / name).exists():
                shutil.copy2(source / name, target / name)
    ids = ", ".join(m["id"] for m in shown) or "none"
    note = (f"Pictures here for the {len(shown)} worst episodes ({ids}); the run folder has every episode's, "
            "with the recordings they are drawn from." + (f" Rerun: `{rerun}`." if rerun else ""))
    return write_report(dest, metrics.get("suite", run_dir.name), metrics, figures=False, note=note)
