"""An episode's worst moment and worst.gif, a short annotated clip of it.

The moment (``worst_moment``): the first collision, else the first wrong turn, else the longest
lost span, else the smallest gap. The clip (``clip_gif``): tools/frames_draw.py's ``render`` on
each recorded frame around it, half size, a caption above saying why this moment; the reason is
kept in the GIF's comment too, so a report written again without drawing reads it back
(``moment_of_gif``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Optional

import cv2
import numpy as np
from PIL import Image as PILImage

from shared import schema
from tools.eval.episode import Episode
from tools.eval.plots import column, get_in, lost_spans, onsets, route_of
from tools.frames_draw import render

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

    hits = onsets(column(s, "collision", n, False, bool))
    if len(hits):
        at = float(t[hits[0]])
        what = get_in(m, "safety", "collided_with", default=[{}])
        what = (what[0] or {}).get("what") if what else None
        if not what:
            by_seq = ep.truth_by_seq()
            seq = int(column(s, "seq", n, -1, int)[hits[0]])
            what = by_seq[seq].collision_with if seq in by_seq else ""
        return around(at, "collision", f"first collision{f' (with {what})' if what else ''} at t {at:.1f} s")
    wrong = route_of(m).get("wrong_turns") or []
    if wrong:
        w = wrong[0]
        at = float(w.get("t", t[0]))
        return around(at, "wrong_turn", f"first wrong turn: intersection {w.get('index', '?')}, follower "
                                        f"{w.get('follower', '?')}, leader {w.get('leader', '?')}, at t {at:.1f} s")
    lost = lost_spans(m, t, column(s, "lost", n, False, bool))
    if lost:
        t0, t1 = max(lost, key=lambda span: span[1] - span[0])
        return Moment("lost", t0, f"longest lost span: {t1 - t0:.1f} s from t {t0:.1f} s", t0 - 1.0,
                      min(t1, t0 + CLIP_BEFORE_S) + 0.5)
    gap = column(s, "gap", n)
    scored = np.isfinite(gap) & (t >= 1.0)
    if not scored.any():
        scored = np.isfinite(gap)
    if not scored.any():
        return around(float(t[0]), "min_gap", "no gap known: the start")
    i = int(np.flatnonzero(scored)[np.argmin(gap[scored])])
    return around(float(t[i]), "min_gap", f"smallest gap {gap[i]:.2f} m at t {t[i]:.1f} s", after=1.5)


def _caption(frame: np.ndarray, lines: list[str], width: int) -> np.ndarray:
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
    """The annotated clip of ``moment`` (tools/frames_draw.py's ``render`` on each recorded frame
    with its lane, targets, sightings, command and truth), half size, the caption (why this moment)
    above; None when no frame was recorded."""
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
            frame = render(entry, ep.state_at(wall))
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


def moment_of_gif(path: Path) -> Optional[Moment]:
    """The moment a clip already drawn was chosen for, from the reason its GIF comment keeps."""
    try:
        with PILImage.open(path) as im:
            text = im.info.get("comment", b"")
    except OSError:
        return None
    text = text.decode(errors="replace") if isinstance(text, bytes) else str(text)
    reason = text.removeprefix("worst moment: ").strip()
    return Moment("", math.nan, reason, math.nan, math.nan) if reason else None
