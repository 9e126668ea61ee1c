"""The eval's pictures, clip and report (tools/eval/plots.py, clip.py, report.py) and the comparison of
two runs (tools/eval/compare.py), on a synthetic episode built in memory: 60 frames with a collision, a
lost span, two trackers, a wrong turn, recorded 64x48 frames and a map of a few tiles."""

from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest
from PIL import Image as PILImage

from shared import schema
from tools.eval import clip, report
from tools.eval import compare as compare_mod
from tools.eval.episode import Episode, MapLayout, add_message
from tools.eval.metrics import series

N, DT, T0_WALL = 60, 0.1, 1_000.0
LOST = range(20, 30)  # neither tracker finds the leader
COLLISION = range(40, 45)  # the follower touches a barrier
LEADER_LEAVES, FOLLOWER_LEAVES = 15, 35
IMAGE_EVERY = 4


def _image(seq: int, stamp: float, wall: float) -> schema.Image:
    img = np.zeros((48, 64, 3), np.uint8)
    img[:, :, 1] = (seq * 4) % 256
    img[20:28, 30:38] = 255
    return schema.Image(seq=seq, stamp=stamp, wall_time=wall, width=64, height=48, data=img.tobytes())


def make_episode(images: bool = True, trackers: tuple[str, ...] = ("aruco", "dolo"), collision: bool = True,
                 tiles: bool = True) -> Episode:
    ep = Episode()
    ts = 0.585
    if tiles:
        kinds = ["straight", "curve_left", "4way", "straight", "grass", "floor"]
        ep.map = MapLayout(name="tiny", tile_size_m=ts,
                           tiles=[{"i": i, "j": 0, "kind": k, "drivable": k not in ("grass", "floor")}
                                  for i, k in enumerate(kinds)],
                           objects=[{"kind": "duckie", "x": 1.2, "y": -0.1}, {"kind": "barrier", "x": 2.3, "y": -0.5}])
    ep.spec = {"id": "ep1", "map": "tiny", "seed": 3, "route": "LR", "trackers": list(trackers)}
    add_message(ep, schema.PlannerState(seq=0, stamp=0.0, wall_time=T0_WALL - 1, state="FOLLOW", queue=["LEFT"],
                                        target_gap_m=0.45, gap_m=0.45))
    for seq in range(N):
        stamp = seq * DT
        wall = T0_WALL + stamp
        gap = 0.45 + 0.2 * math.sin(seq / 6.0)
        fx = 0.2 + 0.05 * seq
        events = []
        if seq == LEADER_LEAVES:
            events.append(schema.IntersectionEvent(robot="leader", kind="leave", tile=[2, 0], turn="LEFT"))
        if seq == FOLLOWER_LEAVES:
            events.append(schema.IntersectionEvent(robot="follower", kind="leave", tile=[2, 0], turn="RIGHT"))
        hit = collision and seq in COLLISION
        truth = schema.GroundTruth(
            seq=seq, stamp=stamp, wall_time=wall,
            follower=schema.Pose2D(x=fx, y=-0.3 + 0.02 * math.sin(seq / 5), theta=0.0),
            leader=schema.Pose2D(x=fx + gap + 0.1, y=-0.3, theta=0.0),
            leader_distance_m=gap, leader_bearing_rad=0.05 * math.sin(seq / 4), leader_yaw_rad=0.02,
            leader_visible=True, marker_visible=seq % 9 != 0, lane_offset_m=0.01 * math.sin(seq / 3),
            lane_heading_rad=0.0, tile=[int(fx // ts), 0], tile_kind="straight", collision=hit,
            collision_with="barrier at (2.30, -0.50)" if hit else "", events=events, follower_speed_mps=0.5,
            leader_speed_mps=0.5)
        add_message(ep, truth)
        add_message(ep, schema.LaneEstimate(seq=seq, stamp=stamp, wall_time=wall + 0.012, valid=True,
                                            lateral_offset_m=0.01, heading_rad=0.0, confidence=0.9))
        for k, name in enumerate(trackers):
            found = seq not in LOST and (name != "aruco" or truth.marker_visible)
            add_message(ep, schema.Target(seq=seq, stamp=stamp, wall_time=wall + 0.02 + 0.01 * k, tracker=name,
                                          found=found, distance_m=gap + 0.01 * (k + 1) if found else 0.0,
                                          bearing_rad=truth.leader_bearing_rad + 0.01 if found else 0.0,
                                          yaw_rad=0.03 if found else 0.0,
                                          box=schema.Box(x0=28, y0=18, x1=40, y1=30) if found else None))
        add_message(ep, schema.Command(seq=seq, stamp=stamp, wall_time=wall + 0.045 + 0.01 * (seq % 3),
                                       linear_mps=0.4, angular_radps=0.1, source="planner"))
        if images and seq % IMAGE_EVERY == 0:
            add_message(ep, _image(seq, stamp, wall))
    return ep


def hand_metrics(eid: str = "ep1", collision: bool = True, wrong_turn: bool = True, lost: bool = True) -> dict:
    """metrics.json of the synthetic episode, written by hand in the spec's layout."""
    return {
        "id": eid, "map": "tiny", "seed": 3, "route_name": "LR", "clock": "lockstep", "trackers": ["aruco", "dolo"],
        "frames": N, "sim_time_s": (N - 1) * DT, "wall_s": 12.0,
        "route": {"leader_intersections": 1, "follower_intersections": 1, "leader_turns": ["LEFT"],
                  "follower_turns": ["RIGHT"], "turns_agreed": 0 if wrong_turn else 1,
                  "wrong_turns": [{"index": 1, "follower": "RIGHT", "leader": "LEFT", "t": FOLLOWER_LEAVES * DT}]
                  if wrong_turn else [],
                  "follower_tiles": [[0, 0], [1, 0]], "leader_tiles": [[0, 0], [1, 0]], "same_tiles": True,
                  "tile_divergence": None, "completed": False, "no_intersections": False},
        "safety": {"collisions": 1 if collision else 0,
                   "collided_with": [{"t": COLLISION[0] * DT, "what": "barrier at (2.30, -0.50)", "tile": [3, 0]}]
                   if collision else [],
                   "min_gap_m": 0.25, "closer_than_stop_s": 0.0, "off_road": 0, "off_road_s": 0.0},
        "lane": {"survival_s": 4.0, "distance_m": 2.0, "centre_deviation_median_m": 0.007,
                 "centre_deviation_p95_m": 0.01, "over_line_s": 0.0, "oncoming_lane_s": 0.0},
        "following": {"gap_error_mean_m": 0.1, "gap_error_rmse_m": 0.14, "in_band": 0.55,
                      "lost_s": 1.0 if lost else 0.0,
                      "lost_spans": [[LOST[0] * DT, LOST[-1] * DT + DT]] if lost else [],
                      "reacquire_mean_s": 1.0, "reacquire_max_s": 1.0},
        "perception": {"trackers": {}, "lane": {}},
        "latency": {"stages": {"frame->lane": {"n": N, "p50_ms": 12.0, "p95_ms": 12.0, "max_ms": 12.0},
                               "frame->command": {"n": N, "p50_ms": 55.0, "p95_ms": 65.0, "max_ms": 65.0}},
                    "dropped": {"lane": 0, "command": 0}, "frames": N},
    }


SUMMARY = {"episodes": 3, "errors": 1, "completed": 0, "with_route": 2, "turns_agreed": 0, "leader_turns": 2,
           "same_tiles": 2, "collisions": 1, "off_road": 0, "in_band_mean": 0.55, "gap_rmse_mean_m": 0.14,
           "lost_s_total": 2.0, "survival_s_total": 8.0, "distance_m_total": 4.0, "centre_deviation_median_m": 0.007,
           "latency": {"frame->command": {"p50_ms": 55.0, "p95_ms": 65.0}}, "wall_s_total": 30.0}


def _open(path: Path, fmt: str) -> PILImage.Image:
    with PILImage.open(path) as im:
        assert im.format == fmt, path
        im.verify()
    return PILImage.open(path)


def test_every_picture_is_drawn_and_valid(tmp_path):
    ep = make_episode()
    figs = report.episode_figures(ep, hand_metrics(), tmp_path)
    assert not figs.failed, figs.failed
    for name in ("trajectory.png", "gap.png", "fig4.png", "fig5.png", "latency.png"):
        assert figs[name] == tmp_path / name
        im = _open(tmp_path / name, "PNG")
        assert im.width > 600 and im.height > 300, (name, im.size)  # a real figure, not the "no data" placeholder
    gif = _open(tmp_path / "worst.gif", "GIF")
    assert 2 <= gif.n_frames <= clip.CLIP_MAX_FRAMES
    # The worst moment is the collision (it beats the wrong turn and the lost span); the first frame says so.
    assert figs.moment.kind == "collision" and figs.moment.t == pytest.approx(COLLISION[0] * DT)
    assert "collision" in gif.info.get("comment", b"").decode() and "barrier" in gif.info["comment"].decode()
    # Frames around the collision only: recorded frames between t0 and t1 of the moment.
    seqs = clip.clip_seqs(ep, figs.moment)
    assert seqs and all(s % IMAGE_EVERY == 0 for s in seqs)
    assert all(figs.moment.t0 <= ep.images[s].stamp <= figs.moment.t1 for s in seqs)
    assert gif.n_frames == len(seqs)
    # Half the rendered size (64 px image -> 32), centred on a canvas wide enough for the caption.
    assert gif.width == clip.CLIP_MIN_WIDTH


def test_the_worst_moment_falls_back_in_order():
    ep = make_episode(collision=False)
    s = series(ep)
    wrong = clip.worst_moment(ep, hand_metrics(collision=False), s)
    assert wrong.kind == "wrong_turn" and wrong.t == pytest.approx(FOLLOWER_LEAVES * DT)
    assert "wrong turn" in wrong.reason and "RIGHT" in wrong.reason
    lost = clip.worst_moment(ep, hand_metrics(collision=False, wrong_turn=False), s)
    assert lost.kind == "lost" and lost.t == pytest.approx(LOST[0] * DT) and "1.0 s" in lost.reason
    smallest = clip.worst_moment(ep, hand_metrics(collision=False, wrong_turn=False, lost=False), s)
    gaps = np.array([t.leader_distance_m for t in ep.truths])
    assert smallest.kind == "min_gap" and smallest.t == pytest.approx(int(np.argmin(gaps)) * DT)
    assert clip.worst_moment(Episode(), hand_metrics(), series(Episode())) is None


@pytest.mark.parametrize("kwargs", [dict(images=False, trackers=(), tiles=False), dict(trackers=(), tiles=False)])
def test_pictures_with_parts_missing(tmp_path, kwargs):
    ep = make_episode(**kwargs)
    figs = report.episode_figures(ep, {"id": "bare"}, tmp_path)
    assert not figs.failed, figs.failed
    for name in ("trajectory.png", "gap.png", "fig4.png", "fig5.png", "latency.png"):
        _open(tmp_path / name, "PNG")
    assert ("worst.gif" in figs) == kwargs.get("images", True)
    if not kwargs.get("images", True):
        assert any("clip skipped" in note for note in figs.notes)


def test_an_empty_episode_draws_placeholders(tmp_path):
    figs = report.episode_figures(Episode(), {}, tmp_path)
    assert not figs.failed, figs.failed
    for name in ("trajectory.png", "gap.png", "fig4.png", "fig5.png", "latency.png"):
        _open(tmp_path / name, "PNG")
    assert "worst.gif" not in figs


def _links(markdown: str) -> list[str]:
    return [target for target in re.findall(r"\]\(([^)#][^)]*)\)", markdown)]


def test_report_tables_links_and_errors(tmp_path):
    ep_with, ep_without = make_episode(), make_episode(images=False)
    ep_without.spec = dict(ep_without.spec, id="ep2")
    metrics = {"suite": "tiny", "suite_file": "evals/tiny.yaml", "summary": SUMMARY,
               "episodes": [hand_metrics("ep1"), hand_metrics("ep2"),
                            {"id": "ep3", "map": "tiny", "seed": 4, "error": "sim did not start: boom"}]}
    loaded = []

    def loader(eid: str) -> Episode:
        loaded.append(eid)
        return {"ep1": ep_with, "ep2": ep_without}[eid]

    path = report.write_report(tmp_path, "tiny", metrics, loader)
    assert path == tmp_path / "report.md"
    text = path.read_text()
    assert loaded == ["ep1", "ep2"]  # one at a time, never the failed one
    assert text.startswith("# tiny")
    assert "| metric | value | goal |" in text
    assert "| completed (of episodes with a route through intersections) | 0/2 (0 %) | ≥ 90 % ✗ |" in text
    assert "| gap in band, mean over episodes | 55.0 % | ≥ 85 % ✗ |" in text
    assert "turns agreed (of the leader's) | 0/2 (0 %) | ≥ 95 % ✗" in text
    assert report.EPISODE_HEADER in text
    row = next(line for line in text.splitlines() if line.startswith("| [ep1]"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    header = [c.strip() for c in report.EPISODE_HEADER.strip("|").split("|")]
    assert len(cells) == len(header)
    assert dict(zip(header, cells))["route"] == "LR" and dict(zip(header, cells))["in band"] == "55 %"
    assert dict(zip(header, cells))["frame→command p50/p95 (ms)"] == "55/65"
    assert "## Errors" in text and "ep3" in text and "sim did not start: boom" in text
    assert "### ep1" in text and "### ep2" in text and "### ep3" not in text
    links = _links(text)
    for name in ("trajectory.png", "gap.png", "fig4.png", "fig5.png", "latency.png", "worst.gif"):
        assert f"episodes/ep1/{name}" in links
    assert "episodes/ep2/worst.gif" not in links and "episodes/ep2/trajectory.png" in links
    for target in links:
        assert (tmp_path / unquote(target)).is_file(), target
    ep2 = text.split("### ep2", 1)[1]
    assert "clip skipped: no camera frames were recorded" in ep2
    ep1 = text.split("### ep1", 1)[1].split("### ep2", 1)[0]
    assert "Worst moment: first collision" in ep1 and "wrong turn at intersection 1" in ep1
    # Written again without drawing: the same links, the clip's reason read back from the GIF.
    again = report.write_report(tmp_path, "tiny", metrics, lambda eid: pytest.fail("loaded"), figures=False)
    text2 = again.read_text()
    assert _links(text2) == links
    assert "Worst moment: first collision (with barrier" in text2


def test_report_with_the_real_metrics(tmp_path):
    from tools.eval import metrics as metrics_mod

    ep = make_episode()
    m = dict(metrics_mod.episode_metrics(ep), id="ep1", wall_s=3.0)
    doc = {"suite": "tiny", "summary": metrics_mod.suite_metrics([m]), "episodes": [m]}
    text = report.write_report(tmp_path, "tiny", doc, {"ep1": ep}).read_text()
    assert "could not be drawn" not in text
    for target in _links(text):
        assert (tmp_path / unquote(target)).is_file(), target
    assert "episodes/ep1/worst.gif" in _links(text)
    assert "| [ep1](#ep1) | tiny | 3 | LR |" in text


def _run(episodes: list[dict], summary: dict) -> dict:
    return {"suite": "s", "summary": summary, "episodes": episodes}


def test_compare_puts_the_worse_episode_first_and_signs_right():
    better_a, worse_a = hand_metrics("better"), hand_metrics("worse")
    better_b, worse_b = copy.deepcopy(better_a), copy.deepcopy(worse_a)
    worse_b["safety"]["collisions"] = 2
    worse_b["route"]["turns_agreed"] = 0
    worse_a["route"]["turns_agreed"] = 1
    better_b["following"]["in_band"] = 0.9
    better_b["following"]["lost_s"] = 0.2
    sa = dict(SUMMARY, collisions=1, in_band_mean=0.8, gap_rmse_mean_m=0.05, turns_agreed=3, leader_turns=4)
    sb = dict(SUMMARY, episodes=4, collisions=2, in_band_mean=0.9, gap_rmse_mean_m=0.04, turns_agreed=3, leader_turns=4)
    a = _run([better_a, worse_a, hand_metrics("gone")], sa)
    b = _run([worse_b, better_b, hand_metrics("new"), {"id": "gone_b", "error": "x"}], sb)
    text = compare_mod.compare(a, b)

    def row(label: str) -> list[str]:
        line = next(line for line in text.splitlines() if line.startswith(f"| {label} |"))
        return [c.strip() for c in line.strip("|").split("|")]

    assert row("collisions") == ["collisions", "1", "2", "+1", "↑ worse"]
    assert row("gap in band, mean") == ["gap in band, mean", "80.0 %", "90.0 %", "+10.0 pt", "↑ better"]
    assert row("gap RMSE, mean (m)")[3:] == ["-0.010", "↓ better"]
    assert row("turn agreement (of the leader's turns)")[3:] == ["0 pt", "="]
    assert row("episodes")[3:] == ["+1", "↑"]  # neutral: up, neither better nor worse
    worse, better = row("worse"), row("better")
    assert worse[1] == "worse" and float(worse[2]) > 0 and better[1] == "better" and float(better[2]) < 0
    assert text.index("| worse |") < text.index("| better |")
    assert "1 → 2 ↑✗" in worse  # collisions
    assert "only in A: gone" in text and "only in B: new, gone_b" in text
    # The score: a collision more and a turn fewer agreed is worse than in band -1 point is better.
    assert compare_mod.worse_score(worse_a, worse_b) == pytest.approx(2.0)
    assert compare_mod.worse_score(better_a, better_b) == pytest.approx(-5.0 * 0.35 + 0.05 * -0.8)
    assert compare_mod.worse_score(better_a, better_a) == 0


def test_compare_lists_episodes_that_failed_in_one_run():
    a = _run([hand_metrics("e")], SUMMARY)
    b = _run([{"id": "e", "error": "timeout"}], SUMMARY)
    text = compare_mod.compare(a, b)
    assert "**e** failed to run in B only: timeout" in text
    assert compare_mod.compare(b, a).count("failed to run in A only") == 1


def test_publish_keeps_the_worst_episodes_pictures_and_every_link_resolves(tmp_path):
    from tools.eval.report import publish

    run = tmp_path / "run"

    def episode(eid, collisions, in_band):
        (run / "episodes" / eid).mkdir(parents=True)
        for name in ("trajectory.png", "gap.png"):
            (run / "episodes" / eid / name).write_bytes(b"png")
        return {"id": eid, "map": "udem1", "seed": 0, "route_name": "random:2",
                "route": {"leader_turns": ["LEFT"], "follower_turns": ["LEFT"], "turns_agreed": 1,
                          "leader_intersections": 1, "follower_intersections": 1, "same_tiles": True,
                          "wrong_turns": []},
                "safety": {"collisions": collisions, "off_road": 0}, "following": {"in_band": in_band}}

    metrics = {"suite": "t", "summary": {}, "episodes": [episode("good", 0, 0.95), episode("bad", 1, 0.9),
                                                          episode("meh", 0, 0.5)]}
    (run / "metrics.json").write_text(json.dumps(metrics))
    dest = tmp_path / "docs" / "t"
    report = publish(run, dest, pictures=2, rerun="duckiefollow eval t").read_text()
    # the collision first, then the least time in band
    assert sorted(p.name for p in (dest / "episodes").iterdir()) == ["bad", "meh"]
    assert json.loads((dest / "metrics.json").read_text()) == metrics
    assert "Rerun: `duckiefollow eval t`" in report and "(bad, meh)" in report
    links = re.findall(r"\]\((episodes/[^)#]+)\)", report)
    assert links and all((dest / link).exists() for link in links)
    assert "episodes/good/" not in report
