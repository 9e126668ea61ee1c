"""The two ordinal heads for the distance and rotation bins: cross-entropy and a cumulative link model.

Both turn the model's raw per-detection outputs into 5 bin probabilities (for decoding) and a loss
against an integer bin (for training). A bin of -1 ("unknown", ``shared.bins.UNKNOWN``) is masked
out of the loss by the caller (``dolo.train.loss``).

- ``CrossEntropyHead``: 5 logits per detection, softmax, cross-entropy. Knows nothing of the order.
- ``CumulativeLinkHead``: one latent score f per detection and 4 ordered cutpoints
  theta_1 < ... < theta_4 (a parameter of the head, shared by all detections), logit link:
  P(y <= k) = sigmoid(theta_k - f), P(y = k) = P(y <= k) - P(y <= k-1), loss -log P(y = k).
  The cutpoints are ordered by construction: theta_1 is free and theta_k = theta_1 + sum of
  softplus(delta) + a small minimum gap, so no weights (trained or adversarial) can unorder them.

Rotation wrap beyond +-90 degrees (a robot facing the camera). The rotation task runs from
"very left" (bin 0) to "very right" (bin 4) on the line, never a circle: ``shared.bins.rotation_bin``
folds a yaw beyond +-90 degrees back across the line of sight (the bin of atan2(sin yaw, |cos yaw|)),
so a robot facing the camera is binned by which way it is turned, and 180 degrees is "center". The
bin is then a continuous function of the yaw (no jump from bin 0 to bin 4 at 180 degrees, which a
cumulative link model would rank as the worst possible error), and the ordinal scale is honest.
The front/back ambiguity the fold leaves is the continuous yaw head's (sin, cos; ``dolo.train.loss``),
which has no wrap at all; the planner reads yaw from it.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

NUM_BINS = 5
# Smallest gap between consecutive cutpoints: keeps them strictly ordered even when softplus(delta)
# underflows to zero for a very negative delta.
MIN_GAP = 1e-3
# Floor on a middle bin's probability before the log: a bin squeezed between two close cutpoints
# can have P(y = k) of 0 in float32, and -log 0 is inf.
PROB_FLOOR = 1e-7


class CrossEntropyHead(nn.Module):
    """5 logits -> softmax; loss = cross-entropy. ``in_channels`` (per detection) is NUM_BINS."""

    kind = "ce"

    def __init__(self, num_bins: int = NUM_BINS):
        super().__init__()
        self.num_bins = num_bins
        self.in_channels = num_bins

    def probs(self, raw: torch.Tensor) -> torch.Tensor:
        """raw (..., num_bins) -> probabilities (..., num_bins)."""
        return raw.softmax(-1)

    def nll(self, raw: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Per-detection -log P(y = target): raw (N, num_bins), target (N,) long -> (N,)."""
        return F.cross_entropy(raw, target.long(), reduction="none")


class CumulativeLinkHead(nn.Module):
    """Cumulative link (proportional odds, logit link) over ``num_bins`` ordered bins.

    ``in_channels`` (per detection) is 1: the latent score f. Higher f means a higher bin."""

    kind = "clm"

    def __init__(self, num_bins: int = NUM_BINS, first: float = -1.5, spacing: float = 1.0):
        super().__init__()
        self.num_bins = num_bins
        self.in_channels = 1
        # Initial cutpoints evenly spaced around 0 (-1.5, -0.5, 0.5, 1.5 for 5 bins) so that f near 0,
        # what an untrained head gives, is the middle bin and every bin starts reachable.
        self.theta1 = nn.Parameter(torch.tensor(float(first)))
        # softplus^-1(spacing - MIN_GAP): each increment starts at ``spacing``.
        start = torch.tensor(float(spacing) - MIN_GAP)
        self.deltas = nn.Parameter(torch.log(torch.expm1(start)).repeat(num_bins - 2))

    def cutpoints(self) -> torch.Tensor:
        """The (num_bins - 1) cutpoints, strictly increasing for any parameter values."""
        steps = F.softplus(self.deltas) + MIN_GAP
        return torch.cat([self.theta1.reshape(1), self.theta1 + torch.cumsum(steps, 0)])

    @staticmethod
    def _latent(raw: torch.Tensor) -> torch.Tensor:
        # Accept (..., 1) as the head layout has it, or (...) already squeezed.
        return raw[..., 0] if raw.shape[-1:] == (1,) else raw

    def cdf(self, raw: torch.Tensor) -> torch.Tensor:
        """P(y <= k) for k = 0 .. num_bins - 2: raw (..., 1) -> (..., num_bins - 1)."""
        f = self._latent(raw)
        return torch.sigmoid(self.cutpoints() - f[..., None])

    def probs(self, raw: torch.Tensor) -> torch.Tensor:
        """raw (..., 1) -> probabilities (..., num_bins), non-negative, summing to one."""
        cdf = self.cdf(raw)
        zeros, ones = torch.zeros_like(cdf[..., :1]), torch.ones_like(cdf[..., :1])
        full = torch.cat([zeros, cdf, ones], -1)
        # Cutpoints increase and sigmoid is monotone, so each difference is >= 0; the clamp only
        # absorbs float rounding of equal neighbours.
        return (full[..., 1:] - full[..., :-1]).clamp_min(0.0)

    def nll(self, raw: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Per-detection -log P(y = target): raw (N, 1) or (N,), target (N,) long -> (N,).

        The end bins use log-sigmoid directly (exact for any f); middle bins take the log of a
        difference of sigmoids, floored at PROB_FLOOR."""
        f = self._latent(raw)
        target = target.long()
        theta = self.cutpoints()
        last = self.num_bins - 1
        # The end bins: log P(y = 0) = log sigmoid(theta_1 - f); log P(y = last) = log sigmoid(f - theta_last).
        low = -F.logsigmoid(theta[0] - f)
        high = -F.logsigmoid(f - theta[-1])
        upper = torch.sigmoid(theta[target.clamp(0, last - 1)] - f)
        lower = torch.sigmoid(theta[(target - 1).clamp(0, last - 1)] - f)
        middle = -torch.log((upper - lower).clamp_min(PROB_FLOOR))
        return torch.where(target == 0, low, torch.where(target == last, high, middle))


def make_head(kind: str, num_bins: int = NUM_BINS) -> nn.Module:
    """``"ce"`` -> CrossEntropyHead, ``"clm"`` (or ``"cll"``, the paper's name) -> CumulativeLinkHead."""
    kind = kind.lower()
    if kind == "ce":
        return CrossEntropyHead(num_bins)
    if kind in ("clm", "cll"):
        return CumulativeLinkHead(num_bins)
    raise ValueError(f"unknown ordinal head {kind!r}: use 'ce' or 'clm'")
