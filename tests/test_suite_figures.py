"""benchmarks/suite_figures.py on a hand-made metrics.json: the splits, the weighting, the lane aggregation."""

import json

import pytest

from benchmarks import suite_figures as sf


def episode(id_, seed, in_band, sim_time, *, loop=False, clock="lockstep", turns=(3, 3), curve=(100, 0.9, 4.0)):
    frames, valid, heading = curve
    lane_kind = {"frames": frames, "valid": valid, "heading_error_median_deg": heading}
    empty = {"frames": 0, "valid": None, "heading_error_median_deg": None}
    return {
        "id": id_, "map": "loop_x" if loop else "town", "seed": seed, "clock": clock, "sim_time_s": sim_time,
        "route": {"turns_agreed": turns[0], "leader_turns": ["LEFT"] * turns[1], "same_tiles": True, "guesses": 0,
                  "leader_intersections": 0 if loop else turns[1], "no_intersections": loop},
        "safety": {"collisions": 0, "off_road": 0},
        "following": {"in_band": in_band, "below_band": 0.0, "above_band": 1.0 - in_band},
        "lane": {"over_line_s": 1.0, "survival_s": sim_time},
        "perception": {"lane": {"curve": lane_kind, "straight": empty, "intersection": empty}},
    }


def test_headline_weights_time_and_leaves_realtime_out():
    eps = [episode("a", 11, 0.9, 100.0, loop=True, turns=(0, 0)), episode("b", 12, 0.6, 300.0),
           episode("c", 11, 0.1, 50.0, clock="realtime")]
    locked = sf.lockstep(eps)
    assert [e["id"] for e in locked] == ["a", "b"]
    h = sf.headline(locked)
    assert h["in_band"] == pytest.approx(0.75)
    assert h["in_band_time_weighted"] == pytest.approx((0.9 * 100 + 0.6 * 300) / 400)
    assert (h["turns_agreed"], h["leader_turns"]) == (3, 3)
    assert h["over_line"] == pytest.approx(2.0 / 400)


def test_lane_heading_is_the_median_of_episode_medians_weighted_by_frames_with_an_estimate():
    eps = [episode("a", 11, 0.9, 10.0, curve=(100, 0.5, 2.0)), episode("b", 11, 0.9, 10.0, curve=(300, 1.0, 9.0))]
    lane = sf.lane_by_tile(eps)["curve"]
    assert lane["with_estimate"] == pytest.approx(350 / 400)
    assert lane["heading_median_deg"] == 9.0  # 300 frames with an estimate at 9 deg against 50 at 2 deg
    assert "straight" not in sf.lane_by_tile(eps)


def test_cli_prints_the_splits_and_refuses_a_folder_with_no_episodes(tmp_path, capsys):
    path = tmp_path / "metrics.json"
    path.write_text(json.dumps({"episodes": [episode("a", 11, 0.9, 100.0, loop=True, turns=(0, 0)),
                                             episode("b", 12, 0.6, 300.0)]}))
    assert sf.main([str(path)]) == 0
    out = capsys.readouterr().out
    assert "seed 11" in out and "seed 12" in out and "loop maps" in out and "intersection maps" in out
    assert "in band 75.0 %" in out
    assert sf.main([str(tmp_path)]) == 2
    assert "no episodes" in capsys.readouterr().err


def test_out_of_band_is_the_mean_share_per_side_and_state_over_the_episodes_that_split_it():
    a, b, old = episode("a", 11, 0.7, 10.0), episode("b", 12, 0.9, 10.0), episode("c", 13, 0.5, 10.0)
    a["following"]["out_of_band_by_state"] = {"nearer": {"FOLLOWING": 0.1},
                                              "farther": {"GOING_STRAIGHT": 0.15, "WAITING_AT_STOP_LINE": 0.05}}
    b["following"]["out_of_band_by_state"] = {"nearer": {}, "farther": {"GOING_STRAIGHT": 0.1}}
    rows, unsplit = sf.out_of_band([a, b, old])
    assert unsplit == 1
    assert rows == [("farther", "GOING_STRAIGHT", pytest.approx(0.125)), ("nearer", "FOLLOWING", pytest.approx(0.05)),
                    ("farther", "WAITING_AT_STOP_LINE", pytest.approx(0.025))]
