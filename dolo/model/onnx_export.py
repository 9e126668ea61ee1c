"""Export a DoloModel's eval-mode decoded output to ONNX.

Decoding (sigmoid, grid, anchors) is inside the graph; NMS is not (done in numpy by the caller). Uses the
TorchScript exporter (dynamo=False), which writes the file itself and needs no `onnx` package; the input
size is fixed at cfg.input_hw, so grids fold to constants.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import torch
from torch import nn

from dolo.model.yolo import DoloModel


class _Decoded(nn.Module):
    """Eval-mode model that returns only the decoded (B, N, no) tensor: one graph output, simplest to run."""

    def __init__(self, model: DoloModel):
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)[0]


def export_onnx(model: DoloModel, path: str | Path, opset: int = 17, batch: int = 1) -> Path:
    """Write `path`: input 'images' (batch, 3, H, W) float32 RGB 0..1, output 'pred' (batch, N, no)."""
    path = Path(path)
    wrapped = _Decoded(model).eval()
    h, w = model.cfg.input_hw
    x = torch.zeros(batch, 3, h, w)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # the legacy exporter's notice, expected here
        # the head's coordinate channels are traced at the fixed input size, which is what we want
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        torch.onnx.export(
            wrapped, (x,), str(path), opset_version=opset, dynamo=False, input_names=["images"], output_names=["pred"]
        )
    return path
