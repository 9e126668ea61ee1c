"""YOLOv5-style building blocks, written for DOLO.

Shapes in the comments are (B, C, H, W). Every block keeps the spatial size unless it has a stride
(Conv with s=2) or says otherwise (SPPF keeps it too; Upsample doubles it).
"""

from __future__ import annotations

import torch
from torch import nn


def autopad(k: int, p: int | None = None) -> int:
    """'same' padding for an odd kernel: k // 2, so a stride-1 conv keeps H and W and a stride-2 conv halves them."""
    return k // 2 if p is None else p


class Conv(nn.Module):
    """Conv2d -> BatchNorm -> SiLU. No conv bias: the BN's shift makes it redundant.

    (B, c1, H, W) -> (B, c2, H / s, W / s)
    """

    def __init__(self, c1: int, c2: int, k: int = 1, s: int = 1, p: int | None = None, g: int = 1, act: bool = True):
        # ch_in, ch_out, kernel, stride, padding, groups, activation
        super().__init__()
        self.conv = nn.Conv2d(c1, c2, k, s, autopad(k, p), groups=g, bias=False)
        # eps/momentum as YOLOv5 uses: a smaller momentum suits the small, noisy batches of CPU training.
        self.bn = nn.BatchNorm2d(c2, eps=1e-3, momentum=0.03)
        self.act = nn.SiLU() if act else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.conv(x)))


class Bottleneck(nn.Module):
    """1x1 squeeze then 3x3, with a residual when shapes allow it.

    (B, c1, H, W) -> (B, c2, H, W)
    """

    def __init__(self, c1: int, c2: int, shortcut: bool = True, e: float = 0.5):
        # ch_in, ch_out, shortcut, expansion of the hidden channels
        super().__init__()
        c_ = int(c2 * e)  # hidden channels
        self.cv1 = Conv(c1, c_, 1, 1)  # (B, c1, H, W) -> (B, c_, H, W)
        self.cv2 = Conv(c_, c2, 3, 1)  # (B, c_, H, W) -> (B, c2, H, W)
        self.add = shortcut and c1 == c2  # a residual needs matching channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.cv2(self.cv1(x))
        return x + y if self.add else y


class C3(nn.Module):
    """CSP block with 3 convs: half the channels go through n Bottlenecks, half skip them; then concat and fuse.

    The split is what makes it cheap: only c2/2 channels pay for the 3x3 convs.
    (B, c1, H, W) -> (B, c2, H, W)
    """

    def __init__(self, c1: int, c2: int, n: int = 1, shortcut: bool = True, e: float = 0.5):
        # ch_in, ch_out, number of bottlenecks, shortcut, expansion
        super().__init__()
        c_ = int(c2 * e)  # hidden channels
        self.cv1 = Conv(c1, c_, 1, 1)  # (B, c1, H, W) -> (B, c_, H, W), the bottleneck path
        self.cv2 = Conv(c1, c_, 1, 1)  # (B, c1, H, W) -> (B, c_, H, W), the skip path
        self.cv3 = Conv(2 * c_, c2, 1)  # (B, 2c_, H, W) -> (B, c2, H, W), fuse
        self.m = nn.Sequential(*(Bottleneck(c_, c_, shortcut, e=1.0) for _ in range(n)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.cv3(torch.cat((self.m(self.cv1(x)), self.cv2(x)), 1))


class SPPF(nn.Module):
    """Spatial pyramid pooling, fast: three chained 5x5 max-pools (receptive fields 5, 9, 13) concatenated.

    Chaining one 5x5 pool three times equals pools of 5, 9 and 13 at a fraction of the cost.
    (B, c1, H, W) -> (B, c2, H, W)
    """

    def __init__(self, c1: int, c2: int, k: int = 5):
        # ch_in, ch_out, pool kernel
        super().__init__()
        c_ = c1 // 2  # hidden channels
        self.cv1 = Conv(c1, c_, 1, 1)  # (B, c1, H, W) -> (B, c_, H, W)
        self.cv2 = Conv(c_ * 4, c2, 1, 1)  # (B, 4c_, H, W) -> (B, c2, H, W)
        self.m = nn.MaxPool2d(kernel_size=k, stride=1, padding=k // 2)  # keeps H, W

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.cv1(x)
        y1 = self.m(x)
        y2 = self.m(y1)
        return self.cv2(torch.cat((x, y1, y2, self.m(y2)), 1))


class Concat(nn.Module):
    """Concatenate a list of tensors along channels: [(B, c_i, H, W), ...] -> (B, sum c_i, H, W)."""

    def __init__(self, dim: int = 1):
        super().__init__()
        self.d = dim

    def forward(self, xs: list[torch.Tensor]) -> torch.Tensor:
        return torch.cat(xs, self.d)


def upsample() -> nn.Module:
    """Nearest-neighbour x2: (B, C, H, W) -> (B, C, 2H, 2W). Nearest exports to ONNX Resize cleanly."""
    return nn.Upsample(scale_factor=2, mode="nearest")
