"""DOLO's training data pipeline on the committed sample, exported into a temp copy (CPU, a few seconds)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from dolo.train import augment, data
from dolo.train.loss import TARGET_COLUMNS, DoloLoss
from tests.dolo_helpers import export_sample, needs_sample, one_torch_thread  # noqa: F401 (a fixture)

HW = (64, 96)

pytestmark = [needs_sample, pytest.mark.usefixtures("one_torch_thread")]




@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> Path:
    """The sample exported with one episode as train and the other as val."""
    return export_sample(tmp_path_factory.mktemp("dolo_data") / "sample")


def test_items_shapes_and_dtype(exported):
    ds = data.DoloDataset(data.split_dir(exported, "train"), input_hw=HW)
    assert len(ds) == 16 and ds.flip_p == 0.5
    for i in range(len(ds)):
        image, rows = ds[i]
        assert image.shape == (3,) + HW and image.dtype == torch.float32
        assert 0.0 <= float(image.min()) and float(image.max()) <= 1.0 and float(image.max()) > 0.0
        assert rows.dtype == torch.float32 and rows.shape[1] == len(augment.LABEL_COLUMNS)
    assert sum(len(ds[i][1]) for i in range(len(ds))) > 0


def test_image_is_rgb_in_model_layout(exported):
    """Item pixels are prepare()'s RGB letterbox, channels first, divided by 255."""
    ds = data.DoloDataset(data.split_dir(exported, "val"), input_hw=HW)
    image_path, rows = ds.items[0]
    expected, _ = data.labels_mod.prepare(image_path, rows, HW)
    image, _ = ds[0]
    assert np.allclose(image.permute(1, 2, 0).numpy() * 255.0, expected, atol=1e-3)


def test_collate_feeds_the_loss_with_the_real_model(exported):
    loader = data.make_loader(exported, "train", batch_size=4, input_hw=HW, seed=1)
    images, targets = next(iter(loader))
    assert images.shape == (4, 3) + HW and targets.shape[1] == len(TARGET_COLUMNS)
    assert set(targets[:, 0].long().tolist()) <= {0, 1, 2, 3}
    assert torch.all((targets[:, 2:6] >= 0) & (targets[:, 2:6] <= 1))
    torch.manual_seed(0)
    model = pytest.importorskip("dolo.model").build_model("t").train()
    crit = DoloLoss.for_model_config(model.cfg)
    total, terms = crit(model(images), targets)
    assert math.isfinite(float(total.detach())) and all(math.isfinite(v) for v in terms.values())
    assert sum(1 for _ in loader) == len(loader) == 4  # 16 images, batches of 4


def test_collate_offsets_image_index_and_keeps_empty_images():
    rows = torch.tensor([[1, 0.5, 0.5, 0.1, 0.2, 2, 2, 0.8, 0.0, 0.3]])
    img = torch.zeros(3, 8, 8)
    images, targets = data.collate([(img, torch.zeros(0, 10)), (img, rows), (img, rows)])
    assert images.shape == (3, 3, 8, 8)
    assert targets[:, 0].tolist() == [1.0, 2.0]
    assert np.allclose(targets[0, 9:].numpy(), [math.sin(0.3), math.cos(0.3)])


def test_flips_reproducible_per_seed_and_epoch(exported):
    path = data.split_dir(exported, "train")
    a, b = data.DoloDataset(path, input_hw=HW, seed=3), data.DoloDataset(path, input_hw=HW, seed=3)
    flips = [a.flipped(i) for i in range(len(a))]
    assert flips == [b.flipped(i) for i in range(len(b))] and 0 < sum(flips) < len(flips)
    assert torch.equal(a[0][0], b[0][0])
    per_epoch = []
    for epoch in range(6):
        a.set_epoch(epoch)
        per_epoch.append([a.flipped(i) for i in range(len(a))])
    assert per_epoch[0] == flips and len({tuple(f) for f in per_epoch}) > 1
    loader = data.make_loader(exported, "train", batch_size=5, input_hw=HW, seed=3)
    loader.set_epoch(2)
    first = [t for _, t in loader]
    loader.set_epoch(2)
    assert all(torch.equal(x, y) for x, y in zip(first, [t for _, t in loader]))


def test_val_never_flips_and_keeps_order(exported):
    loader = data.make_loader(exported, "val", batch_size=3, input_hw=HW, seed=3)
    assert loader.dataset.flip_p == 0.0 and list(iter(loader.sampler)) == list(range(len(loader.dataset)))
    assert not any(loader.dataset.flipped(i) for i in range(len(loader.dataset)))


def test_flipped_item_boxes_mirror_unflipped(exported):
    # 640x480 -> 256x320 is an exact halving with even padding, so the pixels mirror exactly too
    # (INTER_AREA at a fractional ratio, as to 64x96, is not left-right symmetric).
    ds = data.DoloDataset(data.split_dir(exported, "train"), input_hw=(256, 320))
    c = augment.COL
    checked = 0
    for i in range(len(ds)):
        plain_img, plain = ds.load(i, flip=False)
        flip_img, flipped = ds.load(i, flip=True)
        assert torch.equal(flip_img, plain_img.flip(-1))
        if len(plain):
            assert np.allclose(flipped[:, c["cx"]], 1 - plain[:, c["cx"]], atol=1e-6)
            for k in ("cy", "w", "h", "class", "distance_m"):
                assert torch.allclose(flipped[:, c[k]], plain[:, c[k]], equal_nan=True)
            assert torch.allclose(flipped[:, c["yaw_rad"]], -plain[:, c["yaw_rad"]], equal_nan=True)
            checked += 1
    assert checked > 0


def test_missing_or_empty_split_names_the_path(exported, tmp_path):
    with pytest.raises(FileNotFoundError, match=re.escape(str(exported / "yolo" / "test"))):
        data.make_loader(exported, "test", batch_size=2)
    empty = tmp_path / "yolo" / "train"
    empty.mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="extra.jsonl"):
        data.make_loader(tmp_path, "train", batch_size=2)
    (empty / "extra.jsonl").write_text("")
    with pytest.raises(ValueError, match=re.escape(str(empty)) + ".*empty"):
        data.make_loader(tmp_path, "train", batch_size=2)


def test_worker_processes_give_the_same_epoch(exported):
    """Flips and order come from (seed, epoch, index), not from process state: two workers match none."""
    batches = []
    for workers in (0, 2):
        loader = data.make_loader(exported, "train", batch_size=4, input_hw=HW, seed=5, workers=workers)
        loader.set_epoch(3)
        batches.append(list(loader))
    for (img0, t0), (img2, t2) in zip(*batches):
        assert torch.equal(img0, img2) and torch.equal(t0, t2)
