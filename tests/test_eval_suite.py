"""Suite files: defaults, the maps x seeds matrix, strict keys, and every shipped suite loads."""

from __future__ import annotations

from pathlib import Path

import pytest

from tools.eval import suite as suite_mod
from tools.eval.suite import lane_arguments, planner_arguments, sim_arguments


def write(tmp_path: Path, text: str) -> str:
    path = tmp_path / "s.yaml"
    path.write_text(text)
    return str(path)


def test_the_matrix_crosses_maps_and_seeds_and_episodes_override_the_defaults(tmp_path):
    s = suite_mod.load(write(tmp_path, """
name: t
defaults: {route: random:4, trackers: [aruco], leader: {stop_line_pause_s: 1.0}}
matrix: {maps: [udem1, 4way], seeds: [0, 3]}
episodes:
  - {map: udem1, seed: 9, route: LSR, trackers: "aruco,dolo", leader: {speed_mps: 0.3}, id: special}
"""))
    assert [e["id"] for e in s.episodes] == ["udem1_s0", "udem1_s3", "4way_s0", "4way_s3", "special"]
    assert all(e["route"] == "random:4" for e in s.episodes[:4])
    special = s.episodes[-1]
    assert special["route"] == "LSR" and special["trackers"] == ["aruco", "dolo"]
    # Nested groups merge key by key: the episode's leader keeps the default pause and adds its speed.
    assert special["leader"] == {"stop_line_pause_s": 1.0, "speed_mps": 0.3}
    assert special["clock"] == "lockstep" and special["frames"]["every"] == suite_mod.DEFAULTS["frames"]["every"]


@pytest.mark.parametrize("text, fault", [
    ("matrix: {maps: [udem1]}\ndefaults: {rout: random:4}", "rout"),
    ("matrix: {maps: [udem1]}\ndefaults: {leader: {pause: 1}}", "pause"),
    ("matrix: {maps: [udem1]}\ndefaults: {clock: fast}", "clock"),
    ("matrix: {maps: [udem1]}\ndefaults: {trackers: [sonar]}", "sonar"),
    ("matrix: {maps: [udem1], seeds: [1, 1]}", "two episodes have the id 'udem1_s1'"),
    ("episodes: [{seed: 1}]", "no map"),
    ("name: empty", "no episodes"),
    ("matrix: {maps: [udem1]}\ndefaults: {seed: -1}", "seed must be a whole number"),
    ("matrix: [udem1", "not valid YAML"),
])
def test_a_suite_that_cannot_run_is_refused_naming_the_fault(tmp_path, text, fault):
    with pytest.raises(suite_mod.SuiteError, match=fault.replace("[", r"\[")):
        suite_mod.load(write(tmp_path, text))


def test_only_selects_by_glob_and_a_pattern_matching_nothing_is_an_error(tmp_path):
    s = suite_mod.load(write(tmp_path, "matrix: {maps: [udem1, 4way], seeds: [0, 1]}"))
    assert [e["id"] for e in s.select("udem1_*")] == ["udem1_s0", "udem1_s1"]
    assert [e["id"] for e in s.select("*_s1,4way_s0")] == ["udem1_s1", "4way_s0", "4way_s1"]
    with pytest.raises(suite_mod.SuiteError, match="no episode id matches"):
        s.select("zigzag*")


def test_an_unknown_suite_name_lists_the_known_ones():
    with pytest.raises(suite_mod.SuiteError, match="smoke"):
        suite_mod.load("no_such_suite")


def test_the_shipped_suites_load_and_say_what_the_issue_asks():
    suites = {p.stem: suite_mod.load(p.stem) for p in suite_mod.SUITES_DIR.glob("*.yaml")}
    assert {"paper6", "realistic", "long", "realtime", "smoke"} <= set(suites)
    assert len(suites["paper6"].episodes) == 18
    paper_maps = {e["map"] for e in suites["paper6"].episodes}
    realistic = suites["realistic"].episodes
    assert len({e["map"] for e in realistic} - paper_maps) >= 4 and paper_maps <= {e["map"] for e in realistic}
    assert all(e["leader"]["stop_line_pause_s"] > 0 and e["leader"]["stop_every_s"] > 0
               and e["leader"]["speed_change_every_s"] > 0 for e in realistic)
    assert all(int(e["route"].split(":")[1]) >= 20 for e in suites["long"].episodes)
    assert all(e["clock"] == "realtime" and e["rate"] == 30 for e in suites["realtime"].episodes)
    assert len(suites["smoke"].episodes) == 1


def test_the_three_tracker_suites_run_the_same_episodes_with_their_own_trackers():
    """Issue 13 compares DOLO alone, ArUco alone and both fused on each figure: same maps, seeds, routes."""
    suites = {name: suite_mod.load(name) for name in ("dolo6", "aruco6", "fused6")}
    trackers = {"dolo6": ["dolo"], "aruco6": ["aruco"], "fused6": ["aruco", "dolo"]}

    def without_trackers(episode):
        return {k: v for k, v in episode.items() if k not in ("trackers", "policy")}

    reference = [without_trackers(e) for e in suites["dolo6"].episodes]
    assert len(reference) == 18
    for name, suite in suites.items():
        assert [without_trackers(e) for e in suite.episodes] == reference, name
        assert all(sorted(e["trackers"]) == trackers[name] for e in suite.episodes), name
    assert all(e["policy"] == "fuse" for e in suites["fused6"].episodes)


def test_an_episode_spec_becomes_the_sims_and_planners_command_lines(tmp_path):
    s = suite_mod.load(write(tmp_path, """
matrix: {maps: [udem1]}
defaults: {clock: realtime, leader: {stop_every_s: 12}, sim_set: {domain_rand: true}, policy: fuse,
           planner_set: {gap.target_m: 0.5}, lane_set: {memory.enabled: false}, gap_m: 0.4}
"""))
    spec = s.episodes[0]
    args = sim_arguments(spec, tmp_path / "summary.json", spec["route"], 100)
    text = " ".join(args)
    assert "--map udem1 --seed 0 --route random:6 --max-frames 100 --clock realtime --rate 30.0" in text
    assert "--gap 0.4" in text and "--set leader.stop_every_s=12" in text and "--set domain_rand=True" in text
    assert planner_arguments(spec) == ["--policy", "fuse", "--set", "gap.target_m=0.5"]
    assert lane_arguments(spec) == ["--set", "memory.enabled=False"]  # YAML reads False as false


def test_an_episode_counts_as_finished_only_scored_without_error_and_with_the_same_spec(tmp_path):
    import json

    from tools.eval.cli import finished

    spec = suite_mod.load("smoke").episodes[0]
    folder = tmp_path / "ep"
    folder.mkdir()
    assert not finished(folder, spec)  # nothing there
    (folder / "episode.json").write_text(json.dumps(spec))
    (folder / "metrics.json").write_text(json.dumps({"id": spec["id"], "error": "interrupted"}))
    assert not finished(folder, spec)  # failed or interrupted: run again
    (folder / "metrics.json").write_text(json.dumps({"id": spec["id"]}))
    assert finished(folder, spec)
    assert not finished(folder, dict(spec, seed=spec["seed"] + 1))  # the suite changed the episode
