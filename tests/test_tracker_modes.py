"""The tracker-mode seam: the mode table, each mode's own options and defaults
group, its thread settings, and what an estimate may carry onto the bus."""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

import msgspec
import pytest

from services.tracker import modes
from services.tracker.aruco import ArucoEstimator
from services.tracker.estimator import Estimate
from services.tracker.node import DEFAULTS, build_parser, make_estimator
from services.tracker.threads import Threads
from shared import params, schema
from shared.contract import LEADER_MARKER

TRACKER = Path(__file__).resolve().parent.parent / "services" / "tracker"


def estimator_for(*argv: str) -> ArucoEstimator:
    args = build_parser().parse_args(list(argv))
    return make_estimator(args.tracker_mode, params.load_params(DEFAULTS, args.params, args.set), args)


def test_the_marker_comes_from_the_contract_unless_a_run_says_otherwise():
    est = estimator_for("aruco")
    assert (est.marker_id, est.marker_size_m) == (LEADER_MARKER.id, LEADER_MARKER.size_m)
    assert estimator_for("aruco", "--marker-id", "3", "--marker-size", "0.1").marker_id == 3
    assert estimator_for("aruco", "--set", "aruco.marker_id=5").marker_id == 5
    # The mode's shorthand wins over --set, as it did when the node held it.
    assert estimator_for("aruco", "--set", "aruco.marker_id=5", "--marker-id", "2").marker_id == 2
    assert estimator_for("--marker-size", "0.1", "aruco").marker_size_m == 0.1  # flags in any order


def test_the_yaml_keeps_no_copy_of_the_contracts_marker():
    group = params.load_params(DEFAULTS)["aruco"]
    assert group["marker_id"] is None and group["marker_size_m"] is None and group["dictionary"] is None


def fake_table() -> dict[str, modes.Mode]:
    return {
        "aruco": modes.MODES["aruco"],
        "neural": modes.Mode("neural", "unused:make", options=(modes.Option("--model", "model", str, "weights"),)),
    }


def test_an_option_belongs_to_its_mode_only():
    table = fake_table()
    parser = argparse.ArgumentParser()
    modes.add_arguments(parser, table)
    loaded = {"aruco": {"marker_id": None}, "neural": {"model": "a.onnx"}}
    args = parser.parse_args(["--model", "b.onnx"])
    assert modes.mode_params("neural", loaded, args, table) == {"model": "b.onnx"}
    with pytest.raises(ValueError, match="--model: an option of the neural mode"):
        modes.mode_params("aruco", loaded, args, table)
    args = parser.parse_args(["--marker-id", "4"])
    with pytest.raises(ValueError, match="--marker-id: an option of the aruco mode"):
        modes.check_options("neural", args, table)


def test_the_cli_refuses_another_modes_option(capsys, monkeypatch):
    from services.tracker import node

    monkeypatch.setattr(modes, "MODES", fake_table())
    with pytest.raises(SystemExit):
        node.main(["neural", "--marker-id", "1"])
    assert "--marker-id: an option of the aruco mode, not of neural" in capsys.readouterr().err


def test_thread_settings_are_per_mode_and_checked():
    assert params.load_params(DEFAULTS)["aruco"]["threads"] == {"opencv": 1}
    assert Threads.from_params({"opencv": 2}) == Threads(opencv=2, onnx_intra_op=1)
    with pytest.raises(ValueError, match="threads.opencl"):
        Threads.from_params({"opencl": 1})
    pytest.importorskip("onnxruntime")
    assert Threads(onnx_intra_op=3).onnx_session_options().intra_op_num_threads == 3


def test_the_estimator_module_does_not_import_the_modes_it_serves():
    # aruco.py imports estimator.py; the table lives in modes.py, so there is no cycle.
    tree = ast.parse((TRACKER / "estimator.py").read_text())
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert not any(name and name.startswith("services.tracker") for name in imported)


def test_to_target_derives_box_and_bins_when_the_estimator_gave_none():
    est = Estimate(found=True, distance_m=0.5, yaw_rad=0.3, confidence=0.9,
                   corners=[[10, 20], [30, 20], [30, 44], [10, 44]])
    t = est.to_target("aruco", 3, 0.1, 1.0)
    assert (t.distance_bin, t.rotation_bin) == (2, 1)  # 0.5 m is medium, 17 degrees left is left
    assert (t.box.x0, t.box.y0, t.box.x1, t.box.y1, t.box.label) == (10, 20, 30, 44, "leader")
    assert t.distance_bin_probs == [] and t.rotation_bin_probs == []


def test_to_target_keeps_what_a_detector_gave():
    probs = [0.05, 0.1, 0.7, 0.1, 0.05]
    est = Estimate(found=True, distance_m=0.5, yaw_rad=0.3, confidence=0.8,
                   box=schema.Box(x0=1, y0=2, x1=50, y1=60), label="duckiebot",
                   distance_bin=1, distance_bin_probs=[0.1, 0.6, 0.2, 0.05, 0.05],
                   rotation_bin=2, rotation_bin_probs=probs)
    t = est.to_target("dolo", 4, 0.2, 5.0)
    assert (t.distance_bin, t.rotation_bin) == (1, 2)  # not recomputed from 0.5 m and 0.3 rad
    assert (t.box.x1, t.box.label) == (50, "duckiebot") and t.corners == []
    assert t.rotation_bin_probs == probs
    back = schema.decode(schema.encode(t), schema.Target)
    assert back.distance_bin_probs == [0.1, 0.6, 0.2, 0.05, 0.05]


def test_a_target_recorded_before_the_bin_probabilities_still_decodes():
    old = {"v": 1, "seq": 1, "stamp": 0.0, "wall_time": 0.0, "tracker": "aruco", "found": True, "distance_m": 0.4}
    t = schema.decode(msgspec.msgpack.encode(old), schema.Target)
    assert t.distance_bin_probs == [] and t.rotation_bin_probs == []
