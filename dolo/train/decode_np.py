"""The ordinal and continuous heads' decoding in numpy, for the detect CLI (which must not import torch).

Same maths as ``dolo.train.ordinal`` (tested equal): CE bins are a softmax of 5 logits; CLM bins are
P(y <= k) = sigmoid(theta_k - f) differenced, with the trained cutpoints theta read from the model's
metadata (``DoloLoss.export_meta``). Distance is exp of the log-metres channel; yaw is atan2(sin, cos).
"""

from __future__ import annotations

import numpy as np


def _sigmoid(x: np.ndarray) -> np.ndarray:
    # The two-branch form: never exp of a large positive number, so no overflow warnings.
    out = np.empty_like(x, dtype=np.float64)
    pos = x >= 0
    out[pos] = 1.0 / (1.0 + np.exp(-x[pos]))
    e = np.exp(x[~pos])
    out[~pos] = e / (1.0 + e)
    return out


def ce_probs(logits: np.ndarray) -> np.ndarray:
    """(..., 5) logits -> (..., 5) probabilities."""
    z = np.asarray(logits, dtype=np.float64)
    z = np.exp(z - z.max(-1, keepdims=True))
    return z / z.sum(-1, keepdims=True)


def clm_probs(latent: np.ndarray, cutpoints) -> np.ndarray:
    """(..., 1) or (...) latent f and the 4 increasing cutpoints -> (..., 5) probabilities."""
    f = np.asarray(latent, dtype=np.float64)
    if f.shape[-1:] == (1,):
        f = f[..., 0]
    theta = np.asarray(cutpoints, dtype=np.float64)
    cdf = _sigmoid(theta - f[..., None])
    full = np.concatenate([np.zeros_like(cdf[..., :1]), cdf, np.ones_like(cdf[..., :1])], -1)
    return np.clip(np.diff(full, axis=-1), 0.0, None)


def distance_m(log_distance: np.ndarray) -> np.ndarray:
    return np.exp(np.asarray(log_distance, dtype=np.float64))


def yaw_rad(sin_cos: np.ndarray) -> np.ndarray:
    """(..., 2) sin, cos (not necessarily unit length) -> (...) yaw in (-pi, pi], + left."""
    sc = np.asarray(sin_cos, dtype=np.float64)
    return np.arctan2(sc[..., 0], sc[..., 1])
