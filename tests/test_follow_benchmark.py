"""How benchmarks/follow.py builds its suite and writes its table (on made-up eval metrics; the episodes
themselves are the real closed loop, run by the eval package, and too long for the test suite)."""

from __future__ import annotations

from types import SimpleNamespace

from benchmarks.follow import MAPS, NOTES_HEADING, markdown, score, suite_for, write_report


def metrics(map_name, seed, leader, follower, collisions=0, band=0.9, hits=(), no_intersections=False):
    agreed = sum(a == b for a, b in zip(follower, leader))
    completed = len(leader) >= 4 and len(follower) >= len(leader) and collisions == 0
    return {"id": f"{map_name}_s{seed}", "map": map_name, "seed": seed, "route_name": "random:6", "sim_time_s": 60.0,
            "wall_s": 61.0,
            "route": {"leader_turns": list(leader), "follower_turns": list(follower),
                      "leader_intersections": len(leader), "follower_intersections": len(follower),
                      "turns_agreed": agreed, "completed": completed, "same_tiles": agreed == len(leader),
                      "no_intersections": no_intersections},
            "safety": {"collisions": collisions, "off_road": 0, "collided_with": list(hits)},
            "following": {"in_band": band}}


def test_the_suite_is_paper6_with_the_flags_trackers_and_turns():
    args = SimpleNamespace(turns=4, trackers="aruco,dolo", policy="fuse", max_frames=4500, free_frames=1800,
                           timeout=900.0, maps=",".join(MAPS), seeds="0,1,2")
    suite = suite_for(args)
    assert len(suite.episodes) == 18 and len(MAPS) == 6
    assert all(e["route"] == "random:4" and e["trackers"] == ["aruco", "dolo"] and e["policy"] == "fuse"
               for e in suite.episodes)


def test_an_episode_completes_only_as_the_eval_metrics_say_and_errors_score_nothing():
    four = ["LEFT", "RIGHT", "STRAIGHT", "LEFT"]
    assert score(metrics("m", 0, four, four))["completed"]
    assert not score(metrics("m", 0, four, four, collisions=1))["completed"]
    assert not score({"map": "m", "seed": 0, "route_name": "", "error": "no summary", "wall_s": 1.0})["completed"]


def test_the_table_totals_and_names_what_was_hit():
    turns = ["LEFT", "RIGHT", "STRAIGHT", "LEFT"]
    results = [
        metrics("A", 0, turns, turns, band=0.9),
        metrics("A", 1, turns, ["LEFT", "LEFT", "STRAIGHT", "LEFT"], collisions=1, band=0.7,
                hits=[{"t": 36.2, "tile": [1, 2], "what": "building at (1.44, -1.56)"}]),
        metrics("loop", 0, [], [], band=0.8, no_intersections=True),
    ]
    text = markdown(results)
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
