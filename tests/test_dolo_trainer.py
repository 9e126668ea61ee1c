"""DOLO's training loop on the committed sample (size t, 128x160, one torch thread; seconds)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from dolo.train import trainer
from tests.dolo_helpers import export_sample, needs_sample, one_torch_thread  # noqa: F401 (a fixture)

REPO = Path(__file__).resolve().parents[1]
HW = (128, 160)

pytestmark = [needs_sample, pytest.mark.usefixtures("one_torch_thread")]




@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> Path:
    return export_sample(tmp_path_factory.mktemp("dolo_trainer") / "sample")


def _args(data: Path, out: Path, **kw) -> trainer.TrainArgs:
    base = dict(data=str(data), out=str(out), size="t", epochs=2, batch=8, lr=2e-3, input_hw=HW, threads=1,
                progress=False)
    return trainer.TrainArgs(**{**base, **kw})


@pytest.fixture(scope="module")
def two_epochs(exported, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "full"
    return out, trainer.train(_args(exported, out))


def test_two_epochs_lower_the_loss_and_write_outputs(two_epochs):
    out, lines = two_epochs
    assert [line["epoch"] for line in lines] == [1, 2]
    assert lines[1]["train"]["loss"] < lines[0]["train"]["loss"]
    assert "val" in lines[0] and set(lines[0]["train"]) >= {"loss", "box", "obj", "dist", "yaw"}
    saved = [json.loads(x) for x in (out / trainer.METRICS).read_text().splitlines()]
    assert saved == lines
    ckpt = torch.load(out / trainer.CHECKPOINT, map_location="cpu", weights_only=False)
    assert ckpt["epoch"] == 1 and {"model", "ema", "loss", "optimizer", "scheduler", "config", "args"} <= set(ckpt)


def test_resume_after_epoch_one(exported, tmp_path, two_epochs):
    """A 2-epoch run stopped after epoch 1 and rerun gives the uninterrupted run's epoch 2."""
    _, full = two_epochs
    out = tmp_path / "run"
    first = trainer.train(_args(exported, out), stop_after=1)
    assert [line["epoch"] for line in first] == [1]
    assert first[0]["train"] == pytest.approx(full[0]["train"], rel=1e-6)
    assert torch.load(out / trainer.CHECKPOINT, weights_only=False)["epoch"] == 0
    resumed = trainer.train(_args(exported, out, resume=True))
    assert [line["epoch"] for line in resumed] == [2]
    assert resumed[0]["train"] == pytest.approx(full[1]["train"], rel=1e-5)
    assert resumed[0]["val"] == pytest.approx(full[1]["val"], rel=1e-5)
    assert len((out / trainer.METRICS).read_text().splitlines()) == 2
    assert trainer.train(_args(exported, out)) == []  # all epochs done: nothing more to run


def test_other_args_are_refused(exported, two_epochs):
    out, _ = two_epochs
    with pytest.raises(trainer.TrainError, match="size"):
        trainer.train(_args(exported, out, size="n"))


def test_missing_data_names_the_path(tmp_path):
    with pytest.raises(trainer.TrainError, match=str(tmp_path / "nope")):
        trainer.train(_args(tmp_path / "nope", tmp_path / "out"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(trainer.TrainError, match="yolo/train"):
        trainer.train(_args(tmp_path / "empty", tmp_path / "out"))


def test_freeze_backbone_leaves_backbone_unchanged(exported, tmp_path, two_epochs):
    full_out, _ = two_epochs
    out = tmp_path / "frozen"
    trainer.train(_args(exported, out, epochs=1, freeze_backbone=True, init=str(full_out / trainer.CHECKPOINT)))
    init = torch.load(full_out / trainer.CHECKPOINT, weights_only=False)["ema"]["model"]
    after = torch.load(out / trainer.CHECKPOINT, weights_only=False)["model"]
    backbone = [k for k in after if k.startswith("backbone.")]
    assert backbone and all(torch.equal(after[k], init[k]) for k in backbone)
    assert any(not torch.equal(after[k], init[k]) for k in after if k.startswith("head."))


def test_boxes_only_zeroes_the_other_terms(exported, tmp_path):
    line = trainer.train(_args(exported, tmp_path / "boxes", epochs=1, boxes_only=True))[0]
    t = line["train"]
    assert t["dist"] > 0 and t["yaw"] > 0  # still reported, with weight 0 in the total
    w = trainer.LossWeights.for_head("ce")
    assert t["loss"] == pytest.approx(w.box * t["box"] + w.obj * t["obj"] + w.cls * t["cls"], rel=1e-5)


def test_ema_decay_ramps_and_tracks():
    from dolo.train.ema import ModelEMA

    model = torch.nn.Linear(2, 1)
    ema = ModelEMA(model, decay=0.9, tau=1.0)
    assert ema.current_decay() == 0.0
    with torch.no_grad():
        model.weight.fill_(1.0)
    ema.update(model)  # decay 0.9 * (1 - e^-1) ~ 0.57: the average moves most of the way at first
    first = float(ema.ema.weight[0, 0])
    assert ema.current_decay() == pytest.approx(0.9 * (1 - 2.718281828 ** -1), rel=1e-6)
    for _ in range(200):
        ema.update(model)
    assert ema.current_decay() == pytest.approx(0.9) and float(ema.ema.weight[0, 0]) == pytest.approx(1.0)
    assert first != pytest.approx(1.0)


def test_cli_end_to_end(exported, tmp_path):
    out = tmp_path / "cli"
    cmd = [sys.executable, "-m", "dolo.cli", "train", "--data", str(exported), "--out", str(out), "--size", "t",
           "--epochs", "1", "--batch", "8", "--input", "128x160", "--threads", "1", "--no-progress"]
    child = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env={**os.environ, "OMP_NUM_THREADS": "1"}, start_new_session=True)
    try:
        stdout, stderr = child.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(child.pid, signal.SIGKILL)
        child.communicate()
        pytest.fail("duckiefollow dolo train did not finish in 60 s")
    assert child.returncode == 0, stderr
    assert (out / "last.pt").is_file() and len((out / "metrics.jsonl").read_text().splitlines()) == 1
    bad_cmd = [str(tmp_path / "missing") if part == str(exported) else part for part in cmd]
    bad = subprocess.run(bad_cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and str(tmp_path / "missing") in bad.stderr


def test_init_from_another_config_names_the_field(exported, tmp_path, two_epochs):
    full_out, _ = two_epochs
    with pytest.raises(trainer.TrainError, match="width"):
        trainer.train(_args(exported, tmp_path / "n", size="n", epochs=1, init=str(full_out / trainer.CHECKPOINT)))
    with pytest.raises(trainer.TrainError, match="does not exist"):
        trainer.train(_args(exported, tmp_path / "x", epochs=1, init=str(tmp_path / "none.pt")))


def test_unknown_loss_weight_is_refused_by_name(exported, tmp_path):
    with pytest.raises(trainer.TrainError, match="unknown loss weight.*bogus"):
        trainer.train(_args(exported, tmp_path / "w", loss_weights={"bogus": 1.0}))

