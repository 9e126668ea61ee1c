"""Pictures of an evaluation: precision-recall curves per class, and the bins' confusion matrices."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: files only
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shared import bins  # noqa: E402


def pr_curves(curves: dict, per_class: dict, title: str, path: Path) -> Path:
    """{class: (recall, precision)} at IoU 0.5 -> one plot."""
    fig, ax = plt.subplots(figsize=(5, 4), dpi=110)
    for name, (recall, precision) in curves.items():
        ax.plot(recall, precision, label=f"{name} AP50 {per_class[name]['map50']:.3f}")
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1.02), title=title)
    ax.grid(alpha=0.3)
    if curves:
        ax.legend(loc="lower left")
    else:
        ax.text(0.5, 0.5, "no detections", ha="center", va="center", transform=ax.transAxes)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def confusion_matrices(distance: list, rotation: list, title: str, path: Path) -> Path:
    """Two 5x5 matrices (rows true, columns predicted), shaded by row share, counts written in."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4), dpi=110)
    for ax, matrix, labels, name in ((axes[0], distance, bins.DISTANCE_LABELS, "distance bin"),
                                     (axes[1], rotation, bins.ROTATION_LABELS, "rotation bin")):
        m = np.asarray(matrix, float)
        share = m / np.maximum(m.sum(1, keepdims=True), 1)
        ax.imshow(share, cmap="Blues", vmin=0, vmax=1)
        for i in range(m.shape[0]):
            for j in range(m.shape[1]):
                ax.text(j, i, f"{int(m[i, j])}", ha="center", va="center",
                        color="white" if share[i, j] > 0.6 else "black", fontsize=8)
        ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=8)
        ax.set_yticks(range(len(labels)), labels, fontsize=8)
        ax.set(xlabel="predicted", ylabel="true", title=name)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
