"""DOLO training maths: the ordinal heads, the label-keeping flip and letterbox, the loss (CPU, a few seconds)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from dolo.train import augment, decode_np
from dolo.train import labels as labels_mod
from dolo.train.loss import ANCHORS, STRIDES, DoloLoss, LossWeights, bbox_ciou, labels_to_targets
from dolo.train.ordinal import CrossEntropyHead, CumulativeLinkHead, make_head
from shared import bins
from tests.dolo_helpers import export_sample, needs_sample, one_torch_thread  # noqa: F401 (a fixture)

pytestmark = pytest.mark.usefixtures("one_torch_thread")




def _set_params(head: CumulativeLinkHead, theta1: float, deltas) -> None:
    with torch.no_grad():
        head.theta1.fill_(theta1)
        head.deltas.copy_(torch.as_tensor(deltas, dtype=torch.float32))


ADVERSARIAL = [(0.0, [-100.0, -100.0, -100.0]), (50.0, [80.0, -80.0, 0.0]), (-30.0, [-1e4, 1e4, -1e4]),
               (1e3, [0.0, 0.0, 0.0]), (0.0, [-20.0, 20.0, -20.0])]


@pytest.mark.parametrize("theta1,deltas", ADVERSARIAL)
def test_clm_cutpoints_ordered_and_probs_sum_to_one_adversarial(theta1, deltas):
    head = CumulativeLinkHead()
    _set_params(head, theta1, deltas)
    theta = head.cutpoints()
    assert torch.all(theta[1:] > theta[:-1]), theta
    f = torch.cat([torch.linspace(-1e4, 1e4, 101), torch.tensor([theta1, -1e30, 1e30])])[:, None]
    p = head.probs(f)
    assert torch.all(p >= 0)
    assert torch.allclose(p.sum(-1), torch.ones(len(f)), atol=1e-5)


def test_clm_random_parameters():
    gen = torch.Generator().manual_seed(0)
    head = CumulativeLinkHead()
    for _ in range(200):
        _set_params(head, float(torch.randn(1, generator=gen) * 10), torch.randn(3, generator=gen) * 10)
        theta = head.cutpoints()
        assert torch.all(theta[1:] > theta[:-1])
        p = head.probs(torch.randn(32, 1, generator=gen) * 20)
        assert torch.all(p >= 0) and torch.allclose(p.sum(-1), torch.ones(32), atol=1e-5)


def test_clm_matches_formula_by_hand():
    head = CumulativeLinkHead()
    _set_params(head, -0.7, [0.3, -1.0, 2.0])
    sp = lambda x: math.log1p(math.exp(x))  # noqa: E731
    theta = [-0.7]
    for d in (0.3, -1.0, 2.0):
        theta.append(theta[-1] + sp(d) + 1e-3)
    assert torch.allclose(head.cutpoints(), torch.tensor(theta), atol=1e-6)
    sig = lambda x: 1 / (1 + math.exp(-x))  # noqa: E731
    for f in (-3.0, -0.5, 0.0, 0.4, 2.5):
        cdf = [0.0] + [sig(t - f) for t in theta] + [1.0]
        expected = [cdf[k + 1] - cdf[k] for k in range(5)]
        got = head.probs(torch.tensor([[f]]))[0]
        assert torch.allclose(got, torch.tensor(expected), atol=1e-6)
        nll = head.nll(torch.full((5, 1), f), torch.arange(5))
        assert torch.allclose(nll, -torch.log(torch.tensor(expected)), atol=1e-5)


@pytest.mark.parametrize("kind", ["ce", "clm"])
def test_ordinal_losses_finite_with_gradients(kind):
    head = make_head(kind)
    raw = (torch.randn(16, head.in_channels) * 50).requires_grad_()
    target = torch.arange(16) % 5
    loss = head.nll(raw, target).mean()
    assert torch.isfinite(loss)
    loss.backward()
    assert raw.grad is not None and torch.isfinite(raw.grad).all() and raw.grad.abs().sum() > 0
    if kind == "clm":
        assert head.theta1.grad is not None and torch.isfinite(head.deltas.grad).all()
    assert isinstance(make_head("cll"), CumulativeLinkHead) and isinstance(make_head("ce"), CrossEntropyHead)


def _labels(n=6, seed=1):
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(-math.pi, math.pi, n)
    yaw[:3] = [0.05, -0.3, 2.9][:n]
    dist = rng.uniform(0.1, 1.5, n)
    return np.stack([rng.integers(0, 2, n), rng.uniform(0.1, 0.9, n), rng.uniform(0.1, 0.9, n),
                     rng.uniform(0.05, 0.3, n), rng.uniform(0.05, 0.3, n),
                     [bins.distance_bin(d) for d in dist], [bins.rotation_bin(y) for y in yaw], dist,
                     rng.uniform(-0.6, 0.6, n), yaw], 1)


def test_flip_keeps_labels_consistent():
    image = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    labels = _labels()
    labels = np.vstack([labels, [1, 0.5, 0.5, 0.1, 0.1, -1, -1, np.nan, np.nan, np.nan]])
    fimg, flab = augment.hflip(image, labels)
    c = augment.COL
    assert np.array_equal(fimg[:, 0], image[:, -1])
    assert np.allclose(flab[:, c["cx"]], 1 - labels[:, c["cx"]])
    for name in ("class", "cy", "w", "h", "distance_bin", "distance_m"):
        assert np.array_equal(flab[:, c[name]], labels[:, c[name]], equal_nan=True)
    assert np.array_equal(flab[:, c["yaw_rad"]], -labels[:, c["yaw_rad"]], equal_nan=True)
    assert np.array_equal(flab[:, c["bearing_rad"]], -labels[:, c["bearing_rad"]], equal_nan=True)
    for row in flab:
        assert row[c["rotation_bin"]] == bins.rotation_bin(row[c["yaw_rad"]])
    img2, lab2 = augment.hflip(fimg, flab)
    # 1 - (1 - cx) can differ from cx in the last bit; everything else comes back exactly
    assert np.array_equal(img2, image) and np.allclose(lab2, labels, rtol=0, atol=1e-12, equal_nan=True)


def test_letterbox_maps_boxes_and_back():
    image = np.zeros((480, 640, 3), dtype=np.uint8)
    image[100:200, 300:400] = 255  # a white box: x0 300, y0 100, x1 400, y1 200
    label = np.array([[0, 350 / 640, 150 / 480, 100 / 640, 100 / 480, 2, 2, 0.5, 0.0, 0.0]])
    out, lab = augment.letterbox(image, label, (256, 320))  # scale 0.5, 8 rows of padding top and bottom
    assert out.shape == (256, 320, 3) and np.allclose(lab[0, 1:5] * [320, 256, 320, 256], [175, 83, 50, 50])
    assert np.array_equal(lab[:, [0, 5, 6, 7, 8, 9]], label[:, [0, 5, 6, 7, 8, 9]])
    out, lab = augment.letterbox(image, label, (320, 320))  # pads 40 px top and bottom
    cx, cy, w, h = lab[0, 1:5] * 320
    x0, y0, x1, y1 = int(round(cx - w / 2)), int(round(cy - h / 2)), int(round(cx + w / 2)), int(round(cy + h / 2))
    assert out[y0 + 2:y1 - 2, x0 + 2:x1 - 2].min() == 255 and out[:38].max() == augment.PAD_VALUE
    assert out[y0 - 3, cx.astype(int)].max() < 255
    back = augment.unletterbox_xyxy(np.array([[x0, y0, x1, y1]]), (480, 640), (320, 320))
    assert np.allclose(back, [[300, 100, 400, 200]], atol=1)


def test_ciou_identity_and_disjoint():
    a = torch.tensor([[5.0, 5.0, 2.0, 4.0]])
    assert torch.allclose(bbox_ciou(a, a), torch.ones(1), atol=1e-5)
    assert bbox_ciou(a, torch.tensor([[50.0, 50.0, 2.0, 4.0]])) < 0


def _outputs(batch, head, gen, hw=(64, 96)):
    loss = DoloLoss(head=head)
    return loss, [torch.randn(batch, 3, hw[0] // s, hw[1] // s, loss.num_outputs, generator=gen) for s in STRIDES]


@pytest.mark.parametrize("head", ["ce", "clm"])
def test_loss_finite_and_sgd_lowers_it(head):
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    crit, preds = _outputs(2, head, gen)
    labels = [_labels(3, seed=2), _labels(2, seed=3)]
    labels[1][0, 5:10] = [-1, -1, np.nan, np.nan, np.nan]  # unknown bins, distance and yaw: skipped
    targets = labels_to_targets(labels)
    assert targets.shape == (5, 11)
    preds = [p.clone().requires_grad_() for p in preds]
    params = preds + list(crit.parameters())
    # A large step: the objectness term is a mean over every cell, so each free element's gradient is tiny.
    opt = torch.optim.SGD(params, lr=50.0)
    total, terms = crit(preds, targets)
    first = float(total.detach())
    assert math.isfinite(first) and set(terms) == {"box", "obj", "cls", "dist", "rot", "dist_m", "yaw"}
    assert all(math.isfinite(v) for v in terms.values()) and terms["box"] > 0
    for _ in range(25):
        opt.zero_grad()
        total, _ = crit(preds, targets)
        total.backward()
        opt.step()
    assert float(total.detach()) < 0.7 * first, (first, float(total.detach()))
    if head == "clm":
        theta = crit.dist_head.cutpoints()
        assert torch.all(theta[1:] > theta[:-1])


def test_loss_with_tiny_head_and_no_targets():
    """A stand-in conv head learns: the loss falls in a few SGD steps; an empty batch is finite too."""
    torch.manual_seed(0)
    crit = DoloLoss(head="ce", weights=LossWeights.for_head("ce"))
    image = torch.randn(2, 3, 64, 96)
    convs = torch.nn.ModuleList(torch.nn.Conv2d(3, 3 * crit.num_outputs, 1) for _ in STRIDES)

    def forward():
        outs = []
        for conv, s in zip(convs, STRIDES):
            y = conv(torch.nn.functional.avg_pool2d(image, s))
            b, _, h, w = y.shape
            outs.append(y.view(b, 3, crit.num_outputs, h, w).permute(0, 1, 3, 4, 2).contiguous())
        return outs

    targets = labels_to_targets([_labels(3, seed=4), _labels(1, seed=5)])
    opt = torch.optim.SGD(convs.parameters(), lr=1.0)
    first = None
    for _ in range(25):
        opt.zero_grad()
        total, _ = crit(forward(), targets)
        first = float(total.detach()) if first is None else first
        total.backward()
        opt.step()
    assert float(total.detach()) < first
    empty, terms = crit(forward(), labels_to_targets([np.zeros((0, 10)), np.zeros((0, 10))]))
    assert math.isfinite(float(empty.detach())) and terms["box"] == 0 and terms["obj"] > 0
    assert LossWeights.for_head("cll").dist == 0.001 and len(ANCHORS) == 3


@pytest.mark.parametrize("head", ["ce", "clm"])
def test_loss_drives_the_real_model(head):
    """The other half's model (dolo.model) and this loss agree on the layout; a few steps lower the loss."""
    model_mod = pytest.importorskip("dolo.model")
    torch.manual_seed(0)
    model = model_mod.build_model("t", ordinal=head).train()
    crit = DoloLoss.for_model_config(model.cfg)
    assert crit.num_outputs == model.cfg.no
    image = torch.rand(2, 3, 64, 96)
    targets = labels_to_targets([_labels(3, seed=6), _labels(2, seed=7)])
    opt = torch.optim.Adam(list(model.parameters()) + list(crit.parameters()), lr=3e-3)
    losses = []
    for _ in range(5):
        opt.zero_grad()
        total, _ = crit(model(image), targets)
        total.backward()
        opt.step()
        losses.append(float(total.detach()))
    assert all(math.isfinite(v) for v in losses) and losses[-1] < losses[0], losses
    model.eval()
    with torch.no_grad():
        decoded, _ = model(image)
    dist_p, rot_p = crit.ordinal_probs(decoded)
    assert dist_p.shape == decoded.shape[:2] + (5,) and torch.allclose(rot_p.sum(-1), torch.ones(1), atol=1e-5)


@needs_sample
def test_flip_and_letterbox_on_the_exported_sample(tmp_path):
    """Export the committed sample (into a copy), read it back as rows, flip and letterbox real frames."""
    export_sample(tmp_path / "sample", val=False)
    plan = json.loads((tmp_path / "sample" / "plan.json").read_text())
    items = labels_mod.read_split(tmp_path / "sample" / "yolo" / "train")
    assert len(items) == sum(e["images"] for e in plan["episodes"]) and sum(len(r) for _, r in items) > 0
    c = augment.COL
    for image_path, rows in items[::4]:
        for row in rows:  # the labels' bins are shared/bins.py's, so the flip's rule applies to them
            assert row[c["rotation_bin"]] == bins.rotation_bin(row[c["yaw_rad"]])
        img, lab = labels_mod.prepare(image_path, rows, (256, 320), flip=True)
        assert img.shape == (256, 320, 3)
        _, plain = labels_mod.prepare(image_path, rows, (256, 320))
        assert np.allclose(lab[:, c["cx"]], 1 - plain[:, c["cx"]])
        for row in lab:
            assert row[c["rotation_bin"]] == bins.rotation_bin(row[c["yaw_rad"]])
    targets = labels_to_targets([r for _, r in items[:4]])
    assert targets.shape[1] == 11 and torch.isfinite(targets[:, 2:6]).all()


def test_numpy_decoding_matches_torch_heads():
    gen = torch.Generator().manual_seed(3)
    crit = DoloLoss(head="clm")
    _set_params(crit.dist_head, 0.4, [0.5, -2.0, 1.0])
    f = torch.randn(7, 1, generator=gen) * 4
    meta = crit.export_meta()
    assert meta["ordinal"] == "clm" and len(meta["distance_cutpoints"]) == 4
    assert np.allclose(decode_np.clm_probs(f.numpy(), meta["distance_cutpoints"]),
                       crit.dist_head.probs(f).detach().numpy(), atol=1e-6)
    logits = torch.randn(7, 5, generator=gen) * 10
    assert np.allclose(decode_np.ce_probs(logits.numpy()), CrossEntropyHead().probs(logits).numpy(), atol=1e-6)
    assert DoloLoss(head="ce").export_meta() == {"ordinal": "ce"}
    yaw = np.array([0.3, -2.9, 3.1])
    assert np.allclose(decode_np.yaw_rad(np.stack([np.sin(yaw), np.cos(yaw)], -1) * 2.5), yaw)
    assert np.allclose(decode_np.distance_m(np.log([0.3, 1.2])), [0.3, 1.2])


def test_assignment_centre_cell_and_two_nearest_neighbours():
    """A box centred at cell (6.3, 4.7) of P3 goes to its cell, the left one and the lower one, on every
    anchor whose shape is within 4x; P5's anchors (116x90 and up) are over 4x wider than it: none takes it."""
    crit = DoloLoss(head="ce")
    preds = [torch.zeros(1, 3, 64 // s, 96 // s, crit.num_outputs) for s in STRIDES]
    cx, cy = 6.3 * 8 / 96, 4.7 * 8 / 64
    targets = torch.tensor([[0, 0, cx, cy, 16 / 96, 30 / 64, 2, 2, 0.5, 0.0, 1.0]])
    (b, a, gj, gi), tbox, _, anch = crit.build_targets(preds, targets)[0]
    cells = {(int(i), int(j)) for i, j in zip(gi, gj)}
    assert cells == {(6, 4), (5, 4), (6, 5)} and set(a.tolist()) == {0, 1, 2} and len(b) == 9
    assert torch.all((tbox[:, :2] > -0.5) & (tbox[:, :2] < 1.5))  # offsets inside what 2*sigmoid-0.5 reaches
    a5 = crit.build_targets(preds, targets)[2][0][1]
    assert a5.numel() == 0


def test_flip_moves_the_pixels_with_the_box():
    image = np.zeros((48, 64, 3), dtype=np.uint8)
    image[10:20, 5:15] = 255  # pixels 5..14: the box [5, 15) x [10, 20)
    label = np.array([[0, 10 / 64, 15 / 48, 10 / 64, 10 / 48, 1, 0, 0.4, 0.2, 0.6]])
    fimg, flab = augment.hflip(image, label)
    cx, w = flab[0, 1] * 64, flab[0, 3] * 64
    x0, x1 = int(round(cx - w / 2)), int(round(cx + w / 2))
    assert (x0, x1) == (49, 59) and fimg[10:20, x0:x1].min() == 255 and fimg[10:20].sum() == image[10:20].sum()
    assert flab[0, augment.COL["rotation_bin"]] == 4 and flab[0, augment.COL["distance_bin"]] == 1


def test_for_head_overrides_any_weight_including_the_class_term():
    w = LossWeights.for_head("clm", cls=0.05, obj=0.5)
    assert (w.cls, w.obj, w.dist, w.rot) == (0.05, 0.5, 0.001, 0.001)
