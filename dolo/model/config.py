"""DoloConfig: everything needed to rebuild a DOLO model from a checkpoint (stored as a plain dict)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

# YOLOv5's default anchors, (w, h) in input pixels, one row of 3 per output scale (P3/8, P4/16, P5/32).
DEFAULT_ANCHORS: tuple[tuple[tuple[float, float], ...], ...] = (
    ((10, 13), (16, 30), (33, 23)),
    ((30, 61), (62, 45), (59, 119)),
    ((116, 90), (156, 198), (373, 326)),
)

# (width multiplier, depth multiplier), as YOLOv5's model sizes, plus "t", narrower than n: at 256x320 the
# ONNX model alone measured ~12 ms (n) and ~8 ms (t) p50 on 1 onnxruntime thread here, against a 10 ms
# budget for preprocess + model + decode + NMS.
PRESETS: dict[str, tuple[float, float]] = {
    "t": (0.1875, 0.33),
    "n": (0.25, 0.33),
    "s": (0.50, 0.33),
    "m": (0.75, 0.67),
}

ORDINAL_MODES = ("ce", "clm")


@dataclass(frozen=True)
class DoloConfig:
    width: float = 0.25  # channel multiplier
    depth: float = 0.33  # block-repeat multiplier
    nc: int = 2  # classes: 0 duckiebot, 1 duckie
    ordinal: str = "ce"  # "ce": 5 logits per ordinal task; "clm": 1 latent score f per task
    n_bins: int = 5  # distance and rotation bins
    anchors: tuple[tuple[tuple[float, float], ...], ...] = DEFAULT_ANCHORS
    strides: tuple[int, ...] = (8, 16, 32)
    input_hw: tuple[int, int] = (256, 320)  # (H, W), multiples of the largest stride
    names: tuple[str, ...] = field(default=("duckiebot", "duckie"))
    coords: bool = True  # CoordConv: the head sees each cell's position (see dolo.model.yolo.Detect)

    def __post_init__(self) -> None:
        if self.ordinal not in ORDINAL_MODES:
            raise ValueError(f"ordinal must be one of {ORDINAL_MODES}, not {self.ordinal!r}")
        if len(self.anchors) != len(self.strides):
            raise ValueError("one row of anchors per stride")
        if len({len(a) for a in self.anchors}) != 1:
            raise ValueError("every scale needs the same number of anchors")
        if any(s % max(self.strides) for s in self.input_hw):
            raise ValueError(f"input sides {self.input_hw} must be multiples of {max(self.strides)}")
        if len(self.names) != self.nc:
            raise ValueError(f"{len(self.names)} names for {self.nc} classes")

    @classmethod
    def preset(cls, size: str = "n", **kw) -> "DoloConfig":
        w, d = PRESETS[size]
        return cls(width=w, depth=d, **kw)

    @property
    def na(self) -> int:
        """Anchors per scale."""
        return len(self.anchors[0])

    @property
    def ord_out(self) -> int:
        """Outputs per ordinal task: the CE logits, or the CLM's single latent score."""
        return self.n_bins if self.ordinal == "ce" else 1

    def layout(self) -> dict[str, slice]:
        """Where each quantity sits in the last axis of the head's output (agreed with the loss; do not reorder)."""
        sizes = [
            ("box", 4),  # tx, ty, tw, th
            ("obj", 1),
            ("cls", self.nc),
            ("dist", self.ord_out),
            ("rot", self.ord_out),
            ("dist_m", 1),
            ("yaw", 2),  # sin, cos
        ]
        out, i = {}, 0
        for name, n in sizes:
            out[name] = slice(i, i + n)
            i += n
        return out

    @property
    def no(self) -> int:
        """Outputs per anchor."""
        return 4 + 1 + self.nc + 2 * self.ord_out + 1 + 2

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "DoloConfig":
        d = dict(d)
        d["anchors"] = tuple(tuple(tuple(float(x) for x in a) for a in row) for row in d["anchors"])
        d["strides"] = tuple(int(s) for s in d["strides"])
        d["input_hw"] = tuple(int(s) for s in d["input_hw"])
        d["names"] = tuple(d["names"])
        d.setdefault("coords", False)  # checkpoints from before CoordConv
        return cls(**d)
