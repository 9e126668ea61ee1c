"""DOLO model: shapes, size, decoding, gradients and ONNX parity (fast, CPU)."""

import pytest

torch = pytest.importorskip("torch")

from dolo.model import DoloConfig, DoloModel, build_model  # noqa: E402

H, W = 256, 320


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.mark.parametrize("ordinal, no", [("ce", 4 + 1 + 2 + 5 + 5 + 1 + 2), ("clm", 4 + 1 + 2 + 1 + 1 + 1 + 2)])
def test_shapes_train_and_eval(ordinal, no):
    m = build_model("n", ordinal=ordinal)
    assert m.cfg.no == no
    x = torch.rand(2, 3, H, W)
    with torch.no_grad():  # shapes only: no autograd graph, which is most of the cost on 2 shared cores
        raw = m.train()(x)
    assert [tuple(t.shape) for t in raw] == [(2, 3, H // s, W // s, no) for s in (8, 16, 32)]
    with torch.no_grad():
        dec, raw_eval = m.eval()(x)
    n = sum(3 * (H // s) * (W // s) for s in (8, 16, 32))
    assert tuple(dec.shape) == (2, n, no)
    assert [tuple(t.shape) for t in raw_eval] == [(2, 3, H // s, W // s, no) for s in (8, 16, 32)]


def test_layout_matches_agreed_order():
    lay = DoloConfig(ordinal="ce").layout()
    assert [(k, s.start, s.stop) for k, s in lay.items()] == [
        ("box", 0, 4), ("obj", 4, 5), ("cls", 5, 7), ("dist", 7, 12), ("rot", 12, 17), ("dist_m", 17, 18),
        ("yaw", 18, 20),
    ]
    lay = DoloConfig(ordinal="clm").layout()
    assert (lay["dist"].start, lay["rot"].start, lay["yaw"].stop) == (7, 8, 12)


def test_presets_scale_the_model():
    sizes = [sum(p.numel() for p in build_model(k).parameters()) for k in ("t", "n", "s")]
    assert sizes == sorted(sizes)


def test_param_count_n_is_yolov5n_like():
    n = sum(p.numel() for p in build_model("n").parameters())
    print(f"dolo n parameters: {n:,}")
    assert 1.5e6 < n < 2.1e6  # yolov5n is ~1.9 M with 80 classes; ours has a smaller head


def test_config_round_trip_rebuilds_same_model():
    cfg = DoloConfig.preset("n", ordinal="clm", input_hw=(320, 320))
    cfg2 = DoloConfig.from_dict(cfg.to_dict())
    assert cfg2 == cfg
    a, b = DoloModel(cfg), DoloModel(cfg2)
    b.load_state_dict(a.state_dict())


def test_bad_config_refused():
    with pytest.raises(ValueError):
        DoloConfig(ordinal="mse")
    with pytest.raises(ValueError):
        DoloConfig(input_hw=(250, 320))


def test_zeroed_head_decodes_onto_the_grid():
    m = build_model("n").eval()
    for conv in m.head.m:
        torch.nn.init.zeros_(conv.weight)
        torch.nn.init.zeros_(conv.bias)
    with torch.no_grad():
        dec, _ = m(torch.rand(1, 3, H, W))
    # sigmoid(0) = 0.5: centre = (0.5 + col) * stride, size = anchor, obj = cls = 0.5, raw channels 0.
    i = 0
    for s, anchors in zip(m.cfg.strides, m.cfg.anchors):
        ny, nx = H // s, W // s
        blk = dec[0, i : i + 3 * ny * nx].view(3, ny, nx, -1)
        cols = (torch.arange(nx) + 0.5) * s
        rows = (torch.arange(ny) + 0.5) * s
        for a, (aw, ah) in enumerate(anchors):
            torch.testing.assert_close(blk[a, :, :, 0], cols.expand(ny, nx))
            torch.testing.assert_close(blk[a, :, :, 1], rows[:, None].expand(ny, nx))
            torch.testing.assert_close(blk[a, :, :, 2], torch.full((ny, nx), float(aw)))
            torch.testing.assert_close(blk[a, :, :, 3], torch.full((ny, nx), float(ah)))
        torch.testing.assert_close(blk[..., 4:7], torch.full_like(blk[..., 4:7], 0.5))
        torch.testing.assert_close(blk[..., 7:], torch.zeros_like(blk[..., 7:]))
        i += 3 * ny * nx
    assert i == dec.shape[1]


def test_obj_prior_bias():
    m = build_model("n")
    b = m.head.m[0].bias.view(3, -1)
    p = torch.sigmoid(b[:, 4])
    assert torch.all(p < 0.01)  # a few objects over 1280 cells at stride 8, not 0.5


@pytest.mark.parametrize("ordinal", ["ce", "clm"])
def test_gradients_reach_every_parameter(ordinal):
    m = build_model("n", ordinal=ordinal).train()
    raw = m(torch.rand(2, 3, 64, 96))  # a small input: whether gradients reach a weight does not depend on size
    sum(t.square().mean() for t in raw).backward()
    missing = [n for n, p in m.named_parameters() if p.grad is None or not torch.any(p.grad != 0)]
    assert not missing


def test_head_parameters_exclude_backbone():
    m = build_model("n")
    head = {id(p) for p in m.head_parameters()}
    assert head and not any(id(p) in head for p in m.backbone.parameters())


def test_onnx_parity(tmp_path):
    ort = pytest.importorskip("onnxruntime")
    from dolo.model.onnx_export import export_onnx

    m = build_model("n").eval()
    path = export_onnx(m, tmp_path / "dolo.onnx", opset=17)
    x = torch.rand(1, 3, H, W, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        want = m(x)[0].numpy()
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {"images": x.numpy()})[0]
    assert got.shape == want.shape
    # Scores and the raw ordinal/distance/yaw channels: within 1e-4 absolute. Box channels are in input
    # pixels (up to ~400), where one float32 ulp is ~3e-5, so they are held to 1e-5 relative instead.
    assert abs(got[..., 4:] - want[..., 4:]).max() < 1e-4
    np = pytest.importorskip("numpy")
    np.testing.assert_allclose(got[..., :4], want[..., :4], rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("ordinal", ["ce", "clm"])
def test_model_and_loss_fit_one_batch(ordinal):
    """The model's raw outputs feed dolo.train.loss as agreed, and a few steps on one batch lower the loss."""
    loss_mod = pytest.importorskip("dolo.train.loss")
    m = build_model("n", ordinal=ordinal, input_hw=(64, 96)).train()
    crit = loss_mod.DoloLoss(num_classes=m.cfg.nc, head=ordinal)
    assert crit.num_outputs == m.cfg.no
    # [image, class, cx, cy, w, h (normalised), distance_bin, rotation_bin, distance_m, yaw_sin, yaw_cos]
    targets = torch.tensor([
        [0, 0, 0.40, 0.50, 0.30, 0.25, 2, 1, 0.6, 0.0, 1.0],
        [0, 1, 0.75, 0.70, 0.10, 0.12, 0, 4, 0.3, 0.5, 0.866],
        [1, 0, 0.20, 0.30, 0.25, 0.20, 4, 2, 1.5, -0.5, 0.866],
    ])
    x = torch.rand(2, 3, 64, 96)
    opt = torch.optim.Adam(list(m.parameters()) + list(crit.parameters()), lr=3e-3)
    losses = []
    for _ in range(8):
        total, _terms = crit(m(x), targets)
        opt.zero_grad()
        total.backward()
        opt.step()
        losses.append(total.item())
    print(ordinal, ["%.3f" % v for v in losses])
    assert losses[-1] < 0.85 * losses[0], losses  # clm starts lower (weights 0.001 on its ordinal terms)


def test_head_coordinate_channels_span_the_grid():
    """CoordConv: the head's two extra channels run -1..1 across columns and rows, the same for every image."""
    from dolo.model.yolo import Detect

    xy = Detect.coord_channels(torch.zeros(2, 8, 4, 5))
    assert xy.shape == (2, 2, 4, 5)
    assert torch.allclose(xy[0, 0, 0], torch.tensor([-1.0, -0.5, 0.0, 0.5, 1.0]))
    assert torch.allclose(xy[1, 1, :, 3], torch.tensor([-1.0, -1 / 3, 1 / 3, 1.0]))
    m = build_model("t", input_hw=(64, 96))
    assert m.head.m[0].in_channels == m.neck.out_channels[0] + 2
    assert build_model("t", input_hw=(64, 96), coords=False).head.m[0].in_channels == m.neck.out_channels[0]
