"""Exported DOLO models at run time: export with metadata, onnxruntime detection, the detect CLI's JSON.

A tiny model (size t, 128x160) is trained for one epoch on the committed sample and exported, once per
module; its detections are poor, which is fine: these tests check the plumbing, not the accuracy.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import msgspec
import numpy as np
import pytest
import torch

from dolo.infer import metadata, schema
from dolo.infer.detector import Detector, ModelError, read_rgb
from dolo.model import DoloConfig, DoloModel
from dolo.train import trainer
from dolo.train.export import export_checkpoint, train_command
from shared.camera import intrinsics
from tests.dolo_helpers import export_sample, needs_sample, one_torch_thread  # noqa: F401 (a fixture)

REPO = Path(__file__).resolve().parents[1]
HW = (128, 160)

pytestmark = [needs_sample, pytest.mark.usefixtures("one_torch_thread")]


def _train(data: Path, out: Path, ordinal: str) -> Path:
    args = trainer.TrainArgs(data=str(data), out=str(out), size="t", ordinal=ordinal, epochs=1, batch=8, lr=2e-3,
                             input_hw=HW, threads=1, progress=False)
    trainer.train(args)
    return out / trainer.CHECKPOINT


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("dolo_infer")
    data = export_sample(root / "sample")
    out = {"data": data}
    for ordinal in ("ce", "clm"):
        ckpt = _train(data, root / f"run_{ordinal}", ordinal)
        out[ordinal] = (ckpt, export_checkpoint(ckpt, root / f"{ordinal}.onnx"), root / f"{ordinal}.onnx")
    return out


def test_export_metadata_says_how_to_use_and_remake_the_model(models):
    _, doc, path = models["ce"]
    det = Detector(path)
    assert det.meta == json.loads(json.dumps(doc))
    assert det.meta["names"] == ["duckiebot", "duckie"] and det.meta["input_hw"] == list(HW)
    assert det.meta["strides"] == [8, 16, 32] and len(det.meta["anchors"]) == 3
    assert det.meta["bins"]["distance"]["edges_m"] == [0.25, 0.45, 0.7, 1.0]
    assert det.meta["bins"]["rotation"]["labels"][0] == "very left"
    assert det.meta["preprocessing"]["pad_value"] == 114
    training = det.meta["training"]
    assert training["commands"][-1].startswith("duckiefollow dolo train --data ")
    assert "--size t" in training["commands"][-1] and "--input 128x160" in training["commands"][-1]
    assert training["epoch"] == 1 and training["seconds"] > 0
    assert det.meta["camera"]["width"] == 640 and len(det.meta["camera"]["K"]) == 9
    # the sim's own 75-degree camera, not a domain-randomised frame's field of view
    assert det.meta["camera"]["K"][0] == pytest.approx(intrinsics(640, 480, 75.0)[0, 0], abs=1e-3)


def test_onnxruntime_agrees_with_torch_on_the_exported_weights(models):
    ckpt_path, _, path = models["ce"]
    ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    model = DoloModel(DoloConfig.from_dict(ckpt["config"]))
    model.load_state_dict(ckpt["ema"]["model"])
    model.eval()
    det = Detector(path)
    image = read_rgb(sorted((models["data"] / "yolo" / "train" / "images").iterdir())[0])
    tensor = det.preprocess(image)
    with torch.no_grad():
        expected = model(torch.from_numpy(tensor))[0][0].numpy()
    np.testing.assert_allclose(det.run(tensor), expected, rtol=1e-3, atol=1e-3)


def test_clm_export_carries_ordered_cutpoints_and_probabilities_sum_to_one(models):
    _, doc, path = models["clm"]
    for key in ("distance_cutpoints", "rotation_cutpoints"):
        assert len(doc[key]) == 4 and all(a < b for a, b in zip(doc[key], doc[key][1:]))
    det = Detector(path)
    pred = det.run(det.preprocess(np.full((480, 640, 3), 128, np.uint8)))
    dist_p, rot_p = det._bin_probs(pred)
    np.testing.assert_allclose(dist_p.sum(1), 1.0, atol=1e-9)
    np.testing.assert_allclose(rot_p.sum(1), 1.0, atol=1e-9)


def _fake_pred(det: Detector, rows: list[dict]) -> np.ndarray:
    """A decoded-output array holding the given anchors (everything else has objectness 0)."""
    n_out = max(s.stop for s in det.layout.values())
    pred = np.zeros((50, n_out), np.float32)
    for i, r in enumerate(rows):
        pred[i, det.layout["box"]] = r["xywh"]
        pred[i, det.layout["obj"]] = r["obj"]
        pred[i, det.layout["cls"]] = r["cls"]
        dist = np.full(det.layout["dist"].stop - det.layout["dist"].start, -5.0)
        dist[r["dist_bin"]] = 5.0
        pred[i, det.layout["dist"]] = dist
        pred[i, det.layout["dist_m"]] = math.log(r["metres"])
        pred[i, det.layout["yaw"]] = [math.sin(r["yaw"]), math.cos(r["yaw"])]
    return pred


def test_postprocess_thresholds_suppresses_and_maps_back_to_the_image(models):
    det = Detector(models["ce"][2])
    # 128x160 input from 640x480: scale 0.25 -> 160x120, 4 rows of padding at the top.
    box = dict(xywh=[80, 64, 40, 20], obj=0.9, cls=[0.95, 0.05], dist_bin=2, metres=0.5, yaw=0.3)
    overlapping = dict(box, xywh=[82, 64, 40, 20], obj=0.8)  # IoU ~0.9 with the first: suppressed
    duckie = dict(box, xywh=[82, 64, 40, 20], cls=[0.1, 0.9])  # same place, other class: kept
    faint = dict(box, xywh=[20, 20, 10, 10], obj=0.1)  # under the threshold
    dets = det.postprocess(_fake_pred(det, [box, overlapping, duckie, faint]), (480, 640))
    assert [d.class_name for d in dets] == ["duckiebot", "duckie"]
    first = dets[0]
    assert first.score == pytest.approx(0.9 * 0.95, rel=1e-5)
    np.testing.assert_allclose(first.box, [(60 - 0) * 4, (54 - 4) * 4, 100 * 4, (74 - 4) * 4], atol=1e-3)
    assert first.distance_bin == 2 and first.distance_m == pytest.approx(0.5, rel=1e-5)
    assert first.bearing_rad == pytest.approx(0.0, abs=3e-3)  # box centred on the image's centre column
    assert first.yaw_rad == pytest.approx(0.3 + first.bearing_rad, abs=1e-5)  # observation angle + bearing
    assert sum(first.distance_probs) == pytest.approx(1.0)


def test_yaw_is_the_observation_angle_plus_the_bearing(models):
    """The same look (observation angle 0) on the image's left is a yaw to the left by the bearing."""
    det = Detector(models["ce"][2])
    left = dict(xywh=[30, 64, 20, 20], obj=0.9, cls=[0.95, 0.05], dist_bin=2, metres=0.5, yaw=0.0)
    (d,) = det.postprocess(_fake_pred(det, [left]), (480, 640))
    assert d.bearing_rad > 0.3  # well left of the centre line
    assert d.yaw_rad == pytest.approx(d.bearing_rad, abs=1e-5)


def test_a_file_that_is_not_a_dolo_export_is_refused_by_name(models, tmp_path):
    bad = tmp_path / "plain.onnx"
    from dolo.model.onnx_export import export_onnx

    export_onnx(DoloModel(DoloConfig.preset("t", input_hw=HW)), bad)
    with pytest.raises(ModelError, match="no 'dolo' metadata"):
        Detector(bad)
    with pytest.raises(ModelError, match="does not exist"):
        Detector(tmp_path / "missing.onnx")
    with pytest.raises(ModelError, match="lacks"):
        metadata.parse({"dolo": json.dumps({"format": metadata.FORMAT})}, source="x.onnx")


def _cli(*args, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", "dolo", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=timeout)


def test_detect_cli_writes_the_documented_schema_and_reports_bad_images(models, tmp_path):
    images = models["data"] / "yolo" / "train" / "images"
    broken = tmp_path / "broken.jpg"
    broken.write_bytes(b"not a jpeg")
    out = tmp_path / "preds.json"
    res = _cli("detect", "--model", str(models["ce"][2]), str(images), str(broken), "-o", str(out), "--conf",
               "0.001", "--draw", str(tmp_path / "drawn"), "--montage", str(tmp_path / "m.jpg"), "--montage-frames",
               "4", "--no-progress")
    assert res.returncode == 0, res.stderr
    doc = msgspec.json.decode(out.read_bytes(), type=schema.Predictions, strict=True)
    assert len(doc.images) == len(list(images.iterdir()))
    assert [e.image for e in doc.errors] == [str(broken)] and "cannot read image" in doc.errors[0].error
    dets = [d for r in doc.images for d in r.detections]
    assert dets, "at threshold 0.001 even a one-epoch model finds something"
    for r in doc.images:
        for d in r.detections:
            assert 0 <= d.box[0] <= d.box[2] <= r.width and 0 <= d.box[1] <= d.box[3] <= r.height
            assert d.class_name in ("duckiebot", "duckie") and 0 <= d.distance_bin <= 4 and 0 <= d.rotation_bin <= 4
            assert sum(d.distance_probs) == pytest.approx(1, abs=1e-4) and len(d.rotation_probs) == 5
            assert d.distance_m > 0 and -math.pi <= d.yaw_rad <= math.pi
    assert len(list((tmp_path / "drawn").iterdir())) == len(doc.images)
    grid = read_rgb(tmp_path / "m.jpg")
    assert grid.shape[1] == 3 * 426 and grid.shape[0] == 2 * 320  # 4 frames in rows of 3, 640x480 at 426 wide


def test_detect_cli_names_a_missing_model_or_image(models, tmp_path):
    res = _cli("detect", "--model", str(tmp_path / "none.onnx"), str(tmp_path), "-o", str(tmp_path / "p.json"))
    assert res.returncode == 2 and "none.onnx does not exist" in res.stderr and "Traceback" not in res.stderr
    res = _cli("detect", "--model", str(models["ce"][2]), str(tmp_path / "nope.jpg"), "-o", str(tmp_path / "p.json"))
    assert res.returncode == 2 and "no image or folder" in res.stderr


def test_train_command_leaves_defaults_out():
    args = trainer.TrainArgs(data="d", out="o", size="t", freeze_backbone=True, input_hw=(256, 320), init="a.pt")
    assert train_command(vars(args)) == "duckiefollow dolo train --data d --out o --size t --init a.pt " \
                                        "--freeze-backbone"


def test_eval_cli_writes_metrics_plots_and_a_table3(models, tmp_path):
    out = tmp_path / "eval"
    res = _cli("eval", "--model", str(models["ce"][2]), "--data", str(models["data"]), "--splits", "train,val",
               "-o", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    doc = json.loads((out / "eval.json").read_text())
    assert set(doc["splits"]) == {"train", "val"}
    row = doc["splits"]["train"]
    assert 0.0 <= row["map50"] <= 1.0 and row["map50_95"] <= row["map50"]
    assert set(row["per_class"]) == {"duckiebot", "duckie"}
    assert set(row["per_map"]) == {"regress_4way_adam", "udem1"}  # the sample's two maps
    assert row["markerless_duckiebots"]["true_boxes"] > 0
    assert np.asarray(row["distance_bin"]["confusion"]).shape == (5, 5)
    for name in (row["pr_plot"], row["confusion_plot"], "report.md"):
        assert (out / name).stat().st_size > 0
    table = tmp_path / "table3.md"
    res = _cli("table3", "--row", f"tiny={out}", "-o", str(table))
    assert res.returncode == 0, res.stderr
    text = table.read_text()
    assert "### train (of " in text and "paper: CLL, 50 epochs" in text and "| tiny |" in text
    res = _cli("table3", "--row", f"x={tmp_path / 'none'}")
    assert res.returncode == 2 and "no evaluation at" in res.stderr


def test_card_gathers_metadata_metrics_and_latency(models, tmp_path):
    out = tmp_path / "eval"
    assert _cli("eval", "--model", str(models["ce"][2]), "--data", str(models["data"]), "--splits", "val", "-o",
                str(out), "--no-progress").returncode == 0
    latency = tmp_path / "latency.json"
    res = subprocess.run([sys.executable, "benchmarks/dolo_latency.py", "--model", str(models["ce"][2]), "--frames",
                          "5", "--json", str(latency)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "p50" in res.stdout and "target total p50 <= 10 ms" in res.stdout
    card_path = tmp_path / "dolo.json"
    res = _cli("card", "--model", str(models["ce"][2]), "--eval", f"sample={out}", "--latency", str(latency), "-o",
               str(card_path))
    assert res.returncode == 0, res.stderr
    card = json.loads(card_path.read_text())
    assert set(card["metrics"]) == {"sample/val"} and "confusion" not in card["metrics"]["sample/val"]["rotation_bin"]
    assert card["training"]["commands"] and len(card["sha256"]) == 64
    assert card["latency"]["stages"]["total"]["p50_ms"] > 0


def test_train_command_writes_loss_weights_as_the_cli_takes_them():
    args = trainer.TrainArgs(data="d", out="o", loss_weights={"obj": 0.5, "rot": 0.05})
    assert train_command(vars(args)).endswith("--loss-weights obj=0.5,rot=0.05")

