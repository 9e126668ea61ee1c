"""Sub-pixel marker corners from the marker's four outer edges.

OpenCV's corner refinement (cornerSubPix) looks at a window around each corner;
on a 15-30 px marker that window also sees the neighbouring data cells, which
pulls the corner inwards by a few tenths of a pixel and shrinks the marker:
the distance comes out long and the yaw noisy. An edge is better measured along
its whole length: for points along each side we find where the intensity
profile across the edge crosses half-way between the black border and the
white quiet zone (the exact edge position for an anti-aliased step), fit a
line through them, and intersect neighbouring lines.
"""

from __future__ import annotations

from typing import Optional

import cv2
import numpy as np

CELLS = 6  # a 4x4 marker is 6 cells across with its black border


def _edge_points(gray: np.ndarray, a: np.ndarray, b: np.ndarray, outward: np.ndarray, reach: float,
                 step: float, samples: int) -> np.ndarray:
    """Sub-pixel edge crossings along side a->b; (k, 2) px, maybe fewer than ``samples``."""
    ts = np.linspace(0.2, 0.8, samples)  # the middle of the side: corners blur both edges
    offsets = np.arange(-reach, reach + step / 2, step)  # across the edge, inside to outside
    base = a[None, :] + ts[:, None] * (b - a)[None, :]  # (samples, 2)
    grid = base[:, None, :] + offsets[None, :, None] * outward[None, None, :]  # (samples, n, 2)
    profiles = cv2.remap(gray, grid[..., 0].astype(np.float32), grid[..., 1].astype(np.float32),
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
    dark, light = profiles[:, 0], profiles[:, -1]
    contrast = light - dark
    level = (dark + light) / 2.0
    above = profiles >= level[:, None]
    # The first sample at or above half-way, counted from inside: the crossing lies
    # between it and the one before. A profile that starts above (no dark inside)
    # or never rises is not an edge and is dropped.
    first = np.argmax(above, axis=1)
    usable = (contrast > 20.0) & (first > 0) & above[np.arange(samples), first]
    points = []
    for i in np.nonzero(usable)[0]:
        j = first[i]
        lo, hi = profiles[i, j - 1], profiles[i, j]
        frac = (level[i] - lo) / (hi - lo) if hi > lo else 0.5
        points.append(base[i] + (offsets[j - 1] + frac * step) * outward)
    return np.asarray(points).reshape(-1, 2)


def _fit_line(points: np.ndarray) -> Optional[tuple[np.ndarray, np.ndarray]]:
    """(point on line, unit direction) by total least squares; None if too few points."""
    if len(points) < 3:
        return None
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre)
    return centre, vt[0]


def _intersect(l1, l2) -> Optional[np.ndarray]:
    (p1, d1), (p2, d2) = l1, l2
    A = np.array([d1, -d2]).T
    if abs(np.linalg.det(A)) < 1e-6:
        return None
    s, _ = np.linalg.solve(A, p2 - p1)
    return p1 + s * d1


def refine_corners(gray: np.ndarray, corners: np.ndarray, max_shift_px: float = 1.5) -> np.ndarray:
    """Corners (4, 2) refined from the four outer edges; each corner falls back to
    its input when an edge is unusable or the fit moves it implausibly far."""
    corners = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    centre = corners.mean(axis=0)
    side = float(np.mean(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)))
    cell = side / CELLS
    # Stay within one cell of the edge: inside is the black border, outside the
    # white quiet zone, both one cell wide; further on lie data bits and the robot.
    reach = max(1.0, 0.8 * cell)
    step = 0.25
    samples = int(np.clip(side * 0.6, 6, 40))
    lines = []
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        direction = (b - a) / max(np.linalg.norm(b - a), 1e-9)
        normal = np.array([direction[1], -direction[0]])
        if np.dot(normal, (a + b) / 2 - centre) < 0:
            normal = -normal  # point out of the marker
        lines.append(_fit_line(_edge_points(gray, a, b, normal, reach, step, samples)))
    refined = corners.copy()
    for i in range(4):
        # Corner i is where side i-1 (ending at it) meets side i (starting at it).
        before, after = lines[(i - 1) % 4], lines[i]
        if before is None or after is None:
            continue
        point = _intersect(before, after)
        if point is not None and np.linalg.norm(point - corners[i]) <= max_shift_px:
            refined[i] = point
    return refined
