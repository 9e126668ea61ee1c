"""The tracker accuracy benchmark with several modes on the same frames (benchmarks/tracker_accuracy.py),
and the figures command built on it (benchmarks/tracker_figures.py).

The recording is made here from the committed sim frames of tests/data/aruco (JPEG, with the
CameraInfo and GroundTruth the sim published for them): six scenes, one without the leader, each
held for as many frames as a DOLO lock takes (a robot standing still for a tenth of a second).
"""

from __future__ import annotations

import json
from pathlib import Path

import msgspec
import pytest

from benchmarks import tracker_accuracy as ta
from services.tracker.association import AssociationParams
from shared import keys, recording, schema

DATA = Path(__file__).parent / "data" / "aruco"
HOLD = int(AssociationParams().confirm_hits)  # frames per scene: DOLO locks on the last of them


@pytest.fixture(scope="module")
def tiny_recording(tmp_path_factory) -> Path:
    frames = json.loads((DATA / "frames.json").read_text())
    path = tmp_path_factory.mktemp("rec") / "tiny.dfrec"
    with recording.RecordingWriter(path) as writer:
        info = msgspec.convert(frames[0]["info"], schema.CameraInfo)
        writer.write(keys.CAMERA_INFO.key(), schema.encode(info))
        for seq in range(len(frames) * HOLD):
            scene, held = divmod(seq, HOLD)
            frame = frames[scene]
            jpeg = (DATA / frame["file"]).read_bytes()
            stamp = 3.0 * scene + held / 30  # scenes apart beyond the association memory: each stands alone
            image = schema.Image(seq=seq, stamp=stamp, width=info.width, height=info.height, encoding="jpeg",
                                 data=jpeg)
            truth = msgspec.convert(dict(frame["truth"], seq=seq, stamp=stamp), schema.GroundTruth)
            writer.write(keys.CAMERA_IMAGE.key(), schema.encode(image))
            writer.write(keys.SIM_TRUTH.key(), schema.encode(truth))
    return path


def test_modes_run_on_the_same_frames_and_the_table_has_both(tiny_recording, tmp_path, capsys):
    table_path, json_path, plot_path = tmp_path / "t.md", tmp_path / "t.json", tmp_path / "p.png"
    ta.main([str(tiny_recording), "--mode", "aruco,dolo", "--no-timing", "--markdown", str(table_path),
             "--json", str(json_path), "--plot", str(plot_path)])
    table = table_path.read_text()
    assert table in capsys.readouterr().out
    doc = json.loads(json_path.read_text())["modes"]
    assert set(doc) == {"aruco", "dolo"}
    aruco, dolo = doc["aruco"]["rows"], doc["dolo"]["rows"]
    assert len(aruco) == len(dolo) == 6 * HOLD
    assert [(r["recording"], r["seq"]) for r in aruco] == [(r["recording"], r["seq"]) for r in dolo]
    # Each mode's own visibility rule; the no-marker frame is not visible to either.
    assert doc["aruco"]["visible_by"] == "marker_visible" and doc["dolo"]["visible_by"] == "leader_visible"
    assert sum(r["visible"] for r in aruco) == sum(r["visible"] for r in dolo) == 5 * HOLD
    assert doc["aruco"]["within"]["detected"] == 5 * HOLD  # ArUco finds all five committed marker frames
    assert doc["dolo"]["within"]["detected"] >= 3  # a lock on the last frame of at least three scenes
    assert any(r["found"] and r["distance_error_m"] is not None for r in dolo)
    # One table: a column per mode within 1 m and beyond, one row per mode and band.
    head = next(line for line in table.splitlines() if line.startswith("| |"))
    assert "aruco ≤ 1 m" in head and "dolo ≤ 1 m" in head and "aruco > 1 m" in head and "dolo > 1 m" in head
    assert "| marker visible | leader in view |" in table
    assert "| 0.45–0.70 | aruco |" in table and "| 0.45–0.70 | dolo |" in table
    assert plot_path.stat().st_size > 10_000


def test_one_mode_prints_the_aruco_table(tiny_recording, capsys):
    assert ta.main([str(tiny_recording), "--mode", "aruco", "--no-timing"]) == 0
    out = capsys.readouterr().out
    assert f"| detection rate (marker visible) | 100.0 % ({5 * HOLD}/{5 * HOLD}) | ≥ 95 % |" in out
    assert f"| false detections (marker not visible) | 0/{HOLD} | |" in out
    assert "dolo" not in out


def test_mode_list_and_options_of_modes_not_measured():
    assert ta.mode_list("aruco,dolo") == ["aruco", "dolo"]
    for bad in ("aruco,aruco", "sonar", ""):
        with pytest.raises(Exception):
            ta.mode_list(bad)
    with pytest.raises(SystemExit):  # --model is dolo's, and dolo is not measured
        ta.main(["x.dfrec", "--mode", "aruco", "--model", "m.onnx"])


def test_figures_from_one_recording(tiny_recording, tmp_path):
    from benchmarks import tracker_figures

    assert tracker_figures.main([str(tiny_recording), "--modes", "aruco,dolo", "--out", str(tmp_path)]) == 0
    for name in ("fig4_tracking.png", "fig5_error_vs_range.png"):
        assert (tmp_path / name).stat().st_size > 10_000
