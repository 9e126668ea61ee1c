"""The DOLO detector: CSP-Darknet backbone with SPPF, a PAN neck and a 3-scale anchor-based head.

Layer plan as YOLOv5 v6 (channels before the width multiplier, repeats before the depth multiplier):

    backbone                                 (B, 3, H, W) in
      Conv(3, 64, 6, 2, p=2)     P1/2
      Conv(64, 128, 3, 2)        P2/4
      C3(128, n=3)
      Conv(128, 256, 3, 2)       P3/8   -> c3
      C3(256, n=6)
      Conv(256, 512, 3, 2)       P4/16  -> c4
      C3(512, n=9)
      Conv(512, 1024, 3, 2)      P5/32
      C3(1024, n=3), SPPF(1024)         -> c5
    neck (top-down, then bottom-up: PAN)
      Conv(1024, 512, 1) -> h5; up x2; cat c4; C3(1024 -> 512, n=3, no shortcut)
      Conv(512, 256, 1)  -> h4; up x2; cat c3; C3(512 -> 256, n=3, no shortcut)        -> p3 (stride 8)
      Conv(256, 256, 3, 2); cat h4; C3(512 -> 512, n=3, no shortcut)                   -> p4 (stride 16)
      Conv(512, 512, 3, 2); cat h5; C3(1024 -> 1024, n=3, no shortcut)                 -> p5 (stride 32)
    head: one 1x1 conv per scale to na * no channels.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from dolo.model.common import C3, SPPF, Concat, Conv, upsample
from dolo.model.config import DoloConfig


def make_divisible(x: float, divisor: int = 8) -> int:
    """Round channels up to a multiple of 8: keeps convs aligned for fast kernels, as YOLOv5 does."""
    return int(math.ceil(x / divisor) * divisor)


class Backbone(nn.Module):
    """(B, 3, H, W) -> c3 (B, C3, H/8, W/8), c4 (B, C4, H/16, W/16), c5 (B, C5, H/32, W/32)."""

    def __init__(self, ch, rep):
        super().__init__()
        c64, c128, c256, c512, c1024 = (ch(c) for c in (64, 128, 256, 512, 1024))
        self.stem = nn.Sequential(
            Conv(3, c64, 6, 2, 2),  # (B, 3, H, W) -> (B, c64, H/2, W/2); a 6x6/2 conv replaces Focus, same maths
            Conv(c64, c128, 3, 2),  # -> (B, c128, H/4, W/4)
            C3(c128, c128, rep(3)),
            Conv(c128, c256, 3, 2),  # -> (B, c256, H/8, W/8)
            C3(c256, c256, rep(6)),
        )
        self.down4 = nn.Sequential(Conv(c256, c512, 3, 2), C3(c512, c512, rep(9)))  # -> (B, c512, H/16, W/16)
        self.down5 = nn.Sequential(
            Conv(c512, c1024, 3, 2),  # -> (B, c1024, H/32, W/32)
            C3(c1024, c1024, rep(3)),
            SPPF(c1024, c1024, 5),  # widens the receptive field at the coarsest scale, shape kept
        )
        self.out_channels = (c256, c512, c1024)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        c3 = self.stem(x)
        c4 = self.down4(c3)
        c5 = self.down5(c4)
        return c3, c4, c5


class PAN(nn.Module):
    """Top-down (FPN) then bottom-up path: each output scale sees both fine detail and coarse context.

    (c3, c4, c5) -> p3 (B, c256, H/8, W/8), p4 (B, c512, H/16, W/16), p5 (B, c1024, H/32, W/32)
    """

    def __init__(self, ch, rep):
        super().__init__()
        c256, c512, c1024 = (ch(c) for c in (256, 512, 1024))
        n = rep(3)
        self.cat = Concat(1)
        self.up = upsample()
        self.lat5 = Conv(c1024, c512, 1, 1)  # c5 -> h5 (B, c512, H/32, W/32)
        self.td4 = C3(c512 + c512, c512, n, shortcut=False)  # cat(up h5, c4) -> (B, c512, H/16, W/16)
        self.lat4 = Conv(c512, c256, 1, 1)  # -> h4 (B, c256, H/16, W/16)
        self.td3 = C3(c256 + c256, c256, n, shortcut=False)  # cat(up h4, c3) -> p3 (B, c256, H/8, W/8)
        self.down3 = Conv(c256, c256, 3, 2)  # p3 -> (B, c256, H/16, W/16)
        self.bu4 = C3(c256 + c256, c512, n, shortcut=False)  # cat(., h4) -> p4 (B, c512, H/16, W/16)
        self.down4 = Conv(c512, c512, 3, 2)  # p4 -> (B, c512, H/32, W/32)
        self.bu5 = C3(c512 + c512, c1024, n, shortcut=False)  # cat(., h5) -> p5 (B, c1024, H/32, W/32)
        self.out_channels = (c256, c512, c1024)

    def forward(self, c3, c4, c5):
        h5 = self.lat5(c5)
        h4 = self.lat4(self.td4(self.cat([self.up(h5), c4])))
        p3 = self.td3(self.cat([self.up(h4), c3]))
        p4 = self.bu4(self.cat([self.down3(p3), h4]))
        p5 = self.bu5(self.cat([self.down4(p4), h5]))
        return p3, p4, p5


class Detect(nn.Module):
    """Anchor-based head: per scale a 1x1 conv to na * no channels.

    Per anchor the last axis is, in this order (see DoloConfig.layout):
        [tx, ty, tw, th, obj, cls (nc), dist (d_out), rot (r_out), dist_m (1), yaw_sin, yaw_cos]
    with d_out = r_out = n_bins for ordinal="ce" (logits) and 1 for ordinal="clm" (the latent score f;
    the cutpoints live in the loss/ordinal module, not here).

    Training mode returns the raw list [(B, na, H_i, W_i, no) for each stride].
    Eval mode returns (decoded, raw), decoded (B, N, no) with N = sum_i na * H_i * W_i, scale-major then
    anchor, row, column, and YOLOv5's decoding:
        x, y = (sigmoid(tx, ty) * 2 - 0.5 + (col, row)) * stride      box centre, input pixels
        w, h = (sigmoid(tw, th) * 2) ** 2 * anchor                    box size, input pixels (0..4x anchor)
        obj, cls = sigmoid(.)
        dist, rot, dist_m, yaw_sin, yaw_cos: raw; their meaning is the loss's (dolo.train.loss): the ordinal
        heads' logits or latent f, dist_m in log metres (distance = exp), yaw_sin, yaw_cos of the observation
        angle (yaw relative to the line of sight; yaw = atan2(yaw_sin, yaw_cos) + bearing).
    """

    def __init__(self, cfg: DoloConfig, in_channels):
        super().__init__()
        self.nc, self.na, self.no, self.nl = cfg.nc, cfg.na, cfg.no, len(cfg.strides)
        self.register_buffer("stride", torch.tensor(cfg.strides, dtype=torch.float32), persistent=False)
        # anchors in input pixels, (nl, na, 2)
        self.register_buffer("anchors", torch.tensor(cfg.anchors, dtype=torch.float32), persistent=False)
        # CoordConv: each scale's features get two channels more, the cell's column and row scaled to -1..1.
        # A fully convolutional head cannot otherwise tell where in the image a cell is, and the rotation
        # bins are of the yaw relative to the camera's heading, which is the observation angle (what the
        # object looks like, the same anywhere in the image) plus the bearing (where it is).
        self.coords = bool(cfg.coords)
        extra = 2 if self.coords else 0
        self.m = nn.ModuleList(nn.Conv2d(c + extra, self.na * self.no, 1) for c in in_channels)
        self._init_biases(cfg)

    def _init_biases(self, cfg: DoloConfig) -> None:
        # Start obj and cls near their true priors rather than at sigmoid(0) = 0.5: with ~8 objects per
        # image over thousands of anchors, p = 0.5 everywhere gives a huge, noisy objectness loss in the
        # first steps that swamps the box loss (the focal-loss paper's prior-probability init).
        h, w = cfg.input_hw
        for conv, s in zip(self.m, cfg.strides):
            b = conv.bias.view(self.na, self.no).detach()
            b[:, 4] += math.log(8 / ((h / s) * (w / s)))  # ~8 objects per image at this scale's cells
            b[:, 5 : 5 + self.nc] += math.log(0.6 / (self.nc - 0.99))  # classes nearly balanced
            conv.bias = nn.Parameter(b.view(-1))

    @staticmethod
    def coord_channels(x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, 2, H, W): column and row of each cell, -1 at the first, +1 at the last."""
        b, _, ny, nx = x.shape
        # arange, not linspace: the ONNX exporter turns linspace into double-precision ops that Conv refuses.
        col = torch.arange(nx, device=x.device, dtype=x.dtype) * (2.0 / max(nx - 1, 1)) - 1.0
        row = torch.arange(ny, device=x.device, dtype=x.dtype) * (2.0 / max(ny - 1, 1)) - 1.0
        return torch.cat((col.view(1, 1, 1, nx).expand(b, 1, ny, nx), row.view(1, 1, ny, 1).expand(b, 1, ny, nx)), 1)

    def forward(self, xs):
        raw = []
        for i, x in enumerate(xs):
            b, _, ny, nx = x.shape
            if self.coords:
                x = torch.cat((x, self.coord_channels(x)), 1)
            # (B, na*no, H, W) -> (B, na, no, H, W) -> (B, na, H, W, no)
            raw.append(self.m[i](x).view(b, self.na, self.no, ny, nx).permute(0, 1, 3, 4, 2).contiguous())
        if self.training:
            return raw
        return self.decode(raw), raw

    def decode(self, raw):
        out = []
        for i, p in enumerate(raw):
            b, na, ny, nx, no = p.shape
            yv, xv = torch.meshgrid(
                torch.arange(ny, device=p.device, dtype=p.dtype),
                torch.arange(nx, device=p.device, dtype=p.dtype),
                indexing="ij",
            )
            grid = torch.stack((xv, yv), -1).view(1, 1, ny, nx, 2)  # (col, row) per cell
            anchor = self.anchors[i].view(1, na, 1, 1, 2)
            sig = p[..., : 5 + self.nc].sigmoid()
            xy = (sig[..., 0:2] * 2 - 0.5 + grid) * self.stride[i]
            wh = (sig[..., 2:4] * 2) ** 2 * anchor
            out.append(torch.cat((xy, wh, sig[..., 4:], p[..., 5 + self.nc :]), -1).view(b, -1, no))
        return torch.cat(out, 1)


class DoloModel(nn.Module):
    """Backbone + PAN + Detect, sized by cfg.width and cfg.depth. Input (B, 3, H, W), RGB in 0..1."""

    def __init__(self, cfg: DoloConfig | None = None):
        super().__init__()
        self.cfg = cfg or DoloConfig()

        def ch(c: int) -> int:
            return make_divisible(c * self.cfg.width, 8)

        def rep(n: int) -> int:
            return max(round(n * self.cfg.depth), 1)

        self.backbone = Backbone(ch, rep)
        self.neck = PAN(ch, rep)
        self.head = Detect(self.cfg, self.neck.out_channels)

    def forward(self, x: torch.Tensor):
        return self.head(self.neck(*self.backbone(x)))

    def head_parameters(self):
        """Everything but the backbone: what 'freeze the backbone' leaves trainable."""
        return [p for n, p in self.named_parameters() if not n.startswith("backbone.")]


def build_model(size: str = "n", **cfg_kw) -> DoloModel:
    """A model from a preset size ('n', 's', 'm') and any DoloConfig overrides."""
    return DoloModel(DoloConfig.preset(size, **cfg_kw))
