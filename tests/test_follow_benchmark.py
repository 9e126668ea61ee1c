"""How benchmarks/follow.py scores episodes and writes its table (on made-up summaries; the
episodes themselves are the real closed loop and too long for the test suite)."""

from __future__ import annotations

from types import SimpleNamespace

from benchmarks.follow import NOTES_HEADING, markdown, score, write_report


def summary(map_name, seed, leader, follower, collisions=0, band=0.9, hits=(), **extra):
    return dict(map_name=map_name, seed=seed, route="".join(t[0] for t in leader), leader_turns=list(leader),
                intersections=len(follower), turns_agreed=sum(a == b for a, b in zip(follower, leader)),
                collisions=collisions, off_road=0, gap_in_band=band, sim_time_s=60.0, wall_s=61.0,
                collided_with=list(hits), **extra)


def test_an_episode_completes_only_with_four_intersections_all_crossed_and_no_collision():
    four = ["LEFT", "RIGHT", "STRAIGHT", "LEFT"]
    assert score(summary("m", 0, four, four))["completed"]
    assert not score(summary("m", 0, four, four, collisions=1))["completed"]
    assert not score(summary("m", 0, four, four[:3]))["completed"]  # the follower did not get through the last
    assert not score(summary("m", 0, four[:3], four[:3]))["completed"]  # a route of 3 is too short to count
    assert not score({"map_name": "m", "seed": 0, "route": "", "error": "no summary", "wall_s": 1.0})["completed"]


def test_the_table_totals_and_names_what_was_hit():
    turns = ["LEFT", "RIGHT", "STRAIGHT", "LEFT"]
    results = [
        summary("A", 0, turns, turns, band=0.9),
        summary("A", 1, turns, ["LEFT", "LEFT", "STRAIGHT", "LEFT"], collisions=1, band=0.7,
                hits=["t 36.2 s, tile (1, 2): building at (1.44, -1.56)"]),
        summary("loop", 0, [], [], band=0.8, no_intersections=True),
    ]
    text = markdown(results, SimpleNamespace())
    assert "| 1/2 = 50% | >= 90% | no |" in text  # the loop map is left out of the completion count
    assert "| 7/8 = 87.5% | >= 95% | no |" in text
    assert "| time with the gap in band (mean over episodes) | 80.0% | >= 85% | no |" in text  # over all three
    assert "- A seed 1: t 36.2 s, tile (1, 2): building at (1.44, -1.56)" in text
    assert "no intersection on their roads" in text and "loop" in text


def test_a_rerun_refreshes_the_tables_and_keeps_the_notes(tmp_path):
    report = tmp_path / "follow.md"
    write_report(report, "# Follow benchmark\n\n| old table |\n")
    assert report.read_text() == "# Follow benchmark\n\n| old table |\n"  # no notes yet: only the tables
    report.write_text(report.read_text() + f"\n{NOTES_HEADING}\n\n- what a person wrote\n")
    write_report(report, "# Follow benchmark\n\n| new table |\n")
    text = report.read_text()
    assert "| new table |" in text and "| old table |" not in text
    assert text.endswith(f"{NOTES_HEADING}\n\n- what a person wrote\n")
