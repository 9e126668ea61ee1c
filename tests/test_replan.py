"""`duckiefollow replan` (tools/eval/replan.py): the planner run again over a recording, off the bus.

The recording is the planner's replay fixture (tests/data, written by tests/make_planner_replay.py
from the same planner core): its inputs, and the commands the core answered them with.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from services.planner import params as planner_params
from shared import keys, schema
from shared.recording import RecordingWriter, read_recording
from tests.make_planner_replay import POLICY
from tests.planner_scenario import CAMERA_FORWARD, camera_info
from tools.eval import episode as episode_mod
from tools.eval import replan

DATA = Path(__file__).parent / "data"


def fixture_episode() -> episode_mod.Episode:
    episode = episode_mod.Episode()
    for name in ("planner_replay_inputs.msgpack", "planner_replay_expected.msgpack"):
        episode_mod.add_records(episode, read_recording(DATA / name))
    return episode


def test_the_same_planner_gives_the_recorded_commands_frame_for_frame():
    episode = fixture_episode()
    frames = list(replan.replan(episode, planner_params.load(), "own", POLICY, CAMERA_FORWARD))
    assert len(frames) == len(episode.lanes) > 400
    assert all(f.recorded is not None for f in frames)
    assert not [f.seq for f in frames if f.differs]
    states = {f.state for f in frames}
    assert {"FOLLOWING", "TURNING_LEFT", "TURNING_RIGHT"} <= states, states


def test_a_changed_parameter_shows_where_it_changes_the_commands_on_either_drive():
    episode = fixture_episode()
    farther = planner_params.load(sets=["gap.target_m=0.60"])
    for drive in ("own", "recorded"):
        frames = list(replan.replan(episode, farther, drive, POLICY, CAMERA_FORWARD))
        assert len(frames) == len(episode.lanes)
        slower = [f for f in frames if f.differs]
        assert slower, drive
        # A longer target gap: the first change is a slower follower, not a different steer.
        assert slower[0].command[0] < slower[0].recorded[0]
    with pytest.raises(ValueError, match="drive"):
        next(replan.replan(episode, farther, "sideways", POLICY, CAMERA_FORWARD))


def test_the_command_prints_the_frames_asked_for_and_the_count_of_differences(tmp_path, capsys):
    path = tmp_path / "ep.mcap"
    with RecordingWriter(path) as writer:
        writer.write(keys.CAMERA_INFO.key(), schema.encode(camera_info()))
        for name in ("planner_replay_inputs.msgpack", "planner_replay_expected.msgpack"):
            for rec in read_recording(DATA / name):
                writer.write(rec.key, rec.payload, t=rec.t)
    assert replan.main([str(path), "--policy", POLICY, "--from", "100", "--to", "110", "--every", "5"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [int(line.split()[0]) for line in lines[:-1]] == [100, 105, 110]
    assert "| lane " in lines[0] and "aruco" in lines[0]
    assert lines[-1].startswith(f"{len(fixture_episode().lanes)} frames replanned")
    assert " 0 commands differ" in lines[-1]


def test_a_missing_episode_or_one_without_a_camera_info_is_a_clear_error(tmp_path, capsys):
    assert replan.main([str(tmp_path / "nowhere")]) == 2
    assert "no such episode" in capsys.readouterr().err
    path = tmp_path / "no_info.mcap"
    with RecordingWriter(path) as writer:
        for rec in read_recording(DATA / "planner_replay_inputs.msgpack"):
            writer.write(rec.key, rec.payload, t=rec.t)
    assert replan.main([str(path)]) == 2
    assert "CameraInfo" in capsys.readouterr().err


def test_an_evaluation_episode_is_replanned_with_its_own_planner_options(tmp_path, capsys, monkeypatch):
    # Replanned with the planner's defaults, an episode the suite ran with `--policy fuse` and its planner_set
    # differed from its first frame (2021 of 2400 commands on loop_dyn_duckiebots seed 12): the options it ran
    # with come from its episode.json, and what is given on the command line goes over them.
    folder = tmp_path / "ep"
    folder.mkdir()
    with RecordingWriter(folder / episode_mod.RECORDING) as writer:
        writer.write(keys.CAMERA_INFO.key(), schema.encode(camera_info()))
        for name in ("planner_replay_inputs.msgpack", "planner_replay_expected.msgpack"):
            for rec in read_recording(DATA / name):
                writer.write(rec.key, rec.payload, t=rec.t)
    (folder / episode_mod.SPEC).write_text('{"id": "ep", "policy": "%s", "planner_set": {"gap.target_m": 0.6}}'
                                           % POLICY)
    seen = []
    monkeypatch.setattr(replan, "replan", lambda episode, params, drive, policy: seen.append((params, policy)) or [])
    assert replan.main([str(folder)]) == 0
    assert seen[-1][1] == POLICY and seen[-1][0].gap.target_m == pytest.approx(0.6)
    assert f"--policy {POLICY} --set gap.target_m=0.6" in capsys.readouterr().err
    assert replan.main([str(folder), "--policy", "prefer=dolo", "--set", "gap.target_m=0.5"]) == 0
    assert seen[-1][1] == "prefer=dolo" and seen[-1][0].gap.target_m == pytest.approx(0.5)
