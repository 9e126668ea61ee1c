"""Lane pose from ground points: a robust fit of the lane's centre curve.

Each ground point (robot frame) lies on a marking whose lateral offset from
the right-lane centre is known (yellow +, white edges -). The lane centre is
modelled, in a lane frame at the robot's foot point, as a circle of curvature
k tangent to the x axis; the robot sits at (0, e) turned by phi. A point p on
the marking at offset o satisfies  p_y - k|p|^2/2 = o - k o^2/2  (exact for
concentric arcs, and the straight line p_y = o when k = 0). We solve for
(e, phi, k) by Gauss-Newton with Huber weights, then gate outliers (the other
lane's lines, cross streets) and solve again. A fit over points is steadier
than the histogram vote Duckietown's lane filter uses, and curvature keeps
curves from biasing the heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

YELLOW, WHITE = 0, 1
FAR_WHITE_MARGIN_M = 0.03  # a pose this near the yellow line (or past it) fits no white as the far edge ...
FAR_WHITE_MAX_HEADING = math.radians(30.0)  # ... nor one turned more than this from the lane
# The fit from the map's bends (fit.retry_starts) moves at most this far, and turns at most this much, a step:
# its points change pieces as the change of curvature moves past them, and a full Gauss-Newton step overshoots.
RETRY_MAX_STEP_M, RETRY_MAX_STEP_RAD = 0.04, 0.15


@dataclass
class LanePose:
    valid: bool
    status: str  # ok | one_line | no_lines | off_road | wrong_way
    lateral_m: float = 0.0  # + left of the right-lane centre
    heading_rad: float = 0.0  # + turned left of the lane direction
    curvature: float = 0.0  # 1/m, + bends left: the lane centre's at the foot point ...
    curvature_ahead: float = 0.0  # ... and past change_ahead_m along it (the fit from the map's bends)
    change_ahead_m: float = 0.0  # 0: one curvature from the foot point on
    confidence: float = 0.0
    rms_m: float = 0.0
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    yellow_points: int = 0
    white_points: int = 0
    remembered_points: int = 0  # of the points fitted, remembered from earlier frames (memory.py)


def _to_lane(q: np.ndarray, x: np.ndarray) -> np.ndarray:
    e, phi = x[0], x[1]
    c, s = math.cos(phi), math.sin(phi)
    return np.column_stack((c * q[:, 0] - s * q[:, 1], e + s * q[:, 0] + c * q[:, 1]))


def _residuals(q, o, x) -> np.ndarray:
    if len(x) == 5:
        return _two_piece_residuals(q, o, x[None, :])[0]
    p = _to_lane(q, x)
    # x[3], when there: the curvature behind the foot point (remembered markings, memory.py), so a
    # bend can begin or end where the robot is: the straight behind it and the arc ahead, or the reverse.
    k = x[2] if len(x) == 3 else np.where(p[:, 0] >= 0.0, x[2], x[3])
    return _arc_residuals(p, o, k)


def _arc_residuals(p: np.ndarray, o, k) -> np.ndarray:
    """Lane-frame points (..., 2) off their marking at offset ``o`` on an arc of curvature ``k`` tangent to
    the x axis at the origin (exact for concentric arcs, the line y = o when k = 0)."""
    r = (p[..., 1] - 0.5 * k * (p ** 2).sum(axis=-1)) - (o - 0.5 * k * o ** 2)
    # Divide by the gradient's norm so residuals are (nearly) metres off the arc.
    grad = np.hypot(k * p[..., 0], 1.0 - k * p[..., 1])
    return r / np.maximum(grad, 0.2)


def _two_piece_residuals(q: np.ndarray, o, xs: np.ndarray) -> np.ndarray:
    """(S, N) residuals of N points under S five-parameter poses (e, phi, k_here, k_there, change): a
    centre curve of curvature k_here at the robot that changes to k_there ``change`` metres along it
    from the foot point (ahead if > 0, behind if < 0), the two pieces tangent where they meet. A point
    past the change is measured in the frame of the change point, so each piece's residual is the
    one-arc residual. The markings keep their straight-road offsets on the bends too: the sim's yellow
    dashes lie 0.29 m from a bend's pivot where it meets the straights, which is where the change is
    decided, and 0.33-0.35 m mid-bend (docs/lane.md); the bend's own offsets measured worse here."""
    e, phi, k_here, k_there, change = (xs[:, j:j + 1] for j in range(5))
    c, sn = np.cos(phi), np.sin(phi)
    p = np.stack((c * q[:, 0] - sn * q[:, 1], e + sn * q[:, 0] + c * q[:, 1]), axis=-1)  # (S, N, 2)
    turn = k_here * change
    bent = np.abs(k_here) > 1e-9
    safe = np.where(bent, k_here, 1.0)
    at_x = np.where(bent, np.sin(turn) / safe, change)
    at_y = np.where(bent, (1.0 - np.cos(turn)) / safe, 0.0)
    dx, dy = p[..., 0] - at_x, p[..., 1] - at_y
    ct, st = np.cos(turn), np.sin(turn)
    there = np.stack((ct * dx + st * dy, -st * dx + ct * dy), axis=-1)
    past = np.where(change >= 0.0, there[..., 0] >= 0.0, there[..., 0] < 0.0)
    return _arc_residuals(np.where(past[..., None], there, p), o, np.where(past, k_there, k_here))


def _solve(q, o, w, x, fp, iterations=6, free=None) -> np.ndarray:
    """Gauss-Newton with Huber weights from ``x``; ``free``: the indices solved for (default all). A
    five-parameter x (a change of curvature at x[4], ``_two_piece_residuals``) keeps its change on the side of the
    robot it started on, and its steps are bounded: the two pieces' residuals switch as points pass it."""
    prior = fp["curvature_prior"]
    free = list(range(len(x))) if free is None else list(free)
    pulled = [j for j in free if j in (2, 3)]  # each curvature pulled towards a straight road
    steps = (1e-4, 1e-4, 1e-3, 1e-3, 1e-3)
    side = math.copysign(1.0, x[4]) if len(x) == 5 else 0.0
    for _ in range(iterations):
        probes = np.tile(x, (len(free) + 1, 1))  # x, then x moved along each free parameter
        probes[np.arange(1, len(free) + 1), free] += [steps[j] for j in free]
        if len(x) == 5:
            rs = _two_piece_residuals(q, o, probes)  # all at once
        else:
            rs = np.array([_residuals(q, o, probe) for probe in probes])
        r = rs[0]
        J = ((rs[1:] - r) / np.array([steps[j] for j in free])[:, None]).T
        huber = np.minimum(1.0, fp["huber_m"] / np.maximum(np.abs(r), 1e-9))
        sw = np.sqrt(w * huber)
        pull = np.zeros((len(pulled), len(free)))
        pull[np.arange(len(pulled)), [free.index(j) for j in pulled]] = prior
        A = np.vstack((J * sw[:, None], pull))
        bvec = np.concatenate((-r * sw, -prior * x[pulled]))
        step, *_ = np.linalg.lstsq(A, bvec, rcond=None)
        full = np.zeros(len(x))
        full[free] = step
        if side:
            full *= min(1.0, RETRY_MAX_STEP_M / max(abs(full[0]), abs(full[4]), 1e-12),
                        RETRY_MAX_STEP_RAD / max(abs(full[1]), 1e-12))
        x = x + full
        x[1] = (x[1] + math.pi) % (2 * math.pi) - math.pi
        x[2:4] = np.clip(x[2:4], -fp["max_curvature"], fp["max_curvature"])
        if side:
            x[4] = side * min(max(side * x[4], 0.0), fp["retry_starts"]["max_change_m"])
        if np.abs(full[:2]).max() < 1e-5:
            break
    return x


def _retry_starts(x, rp: dict, lane: dict, residuals_of, w: np.ndarray, gate: float) -> list[np.ndarray]:
    """Five-parameter starts (e, phi, curvature at the robot, curvature past the change, where it changes)
    for a frame the straight-road starts left without an estimate: Duckietown's bends are arcs of known
    radius, and where one begins or ends is what a few points cannot tell (docs/lane.md). Every shape the
    road can have within the camera's reach (a straight, then a bend; a bend, then a straight; ahead of the
    robot or behind it) at each distance in ``rp["change_m"]``, from the vote's pose and from the lane's
    centre; the ``rp["refine"]`` that explain the points best (truncated squares) go on to the fit."""
    shapes = []
    for bend in (-1.0 / lane["right_centre_radius_m"], 1.0 / lane["left_centre_radius_m"]):
        for here, there in ((0.0, bend), (bend, 0.0)):
            shapes += [(here, there, change) for change in rp["change_m"]]
            shapes += [(here, there, -change) for change in rp["change_m"] if here == bend]  # bend began behind
    starts = np.array([[e, phi, here, there, change] for e, phi in ((x[0], x[1]), (0.0, 0.0))
                       for here, there, change in shapes], dtype=float)
    cost = np.sum(w * np.minimum(residuals_of(starts) ** 2, gate ** 2), axis=1)
    return list(starts[np.argsort(cost, kind="stable")[:int(rp["refine"])]])


def vote(seg_a: np.ndarray, seg_b: np.ndarray, seg_off: np.ndarray, weight: np.ndarray, fp: dict):
    """Duckietown's lane-filter idea: every ground segment votes for the (e, phi)
    that would put its marking where it is; the mode is the starting point."""
    d = seg_b - seg_a
    alpha = np.arctan2(d[:, 1], d[:, 0])
    n = np.column_stack((-np.sin(alpha), np.cos(alpha)))
    e = seg_off - (n * seg_a).sum(axis=1)
    phi = -alpha
    e_edges = np.arange(-0.30, 0.30 + 1e-9, fp["vote_e_m"])
    phi_edges = np.radians(np.arange(-70, 70 + 1e-9, fp["vote_phi_deg"]))
    hist, _, _ = np.histogram2d(e, phi, bins=(e_edges, phi_edges), weights=weight)
    if hist.max() <= 0:
        return None
    hist = np.pad(hist, 1)  # a 3x3 box sum lets neighbouring bins agree
    box = sum(hist[1 + i:hist.shape[0] - 1 + i, 1 + j:hist.shape[1] - 1 + j] for i in (-1, 0, 1) for j in (-1, 0, 1))
    i, j = np.unravel_index(np.argmax(box), box.shape)
    return np.array([(e_edges[i] + e_edges[i + 1]) / 2, (phi_edges[j] + phi_edges[j + 1]) / 2, 0.0])


def fit_lane(points: np.ndarray, offsets: np.ndarray, kinds: np.ndarray,
             seg_a: np.ndarray, seg_b: np.ndarray, seg_off: np.ndarray,
             road_fraction: float, fp: dict, lane: dict, min_x: float = 0.0,
             weights: Optional[np.ndarray] = None, retry: bool = False) -> LanePose:
    """The lane pose from (N, 2) ground points with their markings' offsets and
    kinds, started from the vote of (S, 2) ground segments a -> b. Points behind
    ``min_x`` (axle frame) are not used: only remembered ones can lie behind 0.
    ``weights``: each point's weight in the fit, on top of its distance's and kind's."""
    n_y, n_w = int((kinds == YELLOW).sum()), int((kinds == WHITE).sum())
    near = (points[:, 0] > min_x) & (points[:, 0] <= fp["max_point_distance_m"]) if len(points) else np.zeros(0, bool)
    q, o, kind = points[near], offsets[near], kinds[near]
    none = LanePose(False, "no_lines", yellow_points=n_y, white_points=n_w, inliers=np.zeros(len(points), bool))
    if road_fraction < fp["min_road_fraction"]:
        none.status = "off_road"
        return none
    if len(q) < fp["min_points"] or len(seg_a) == 0:
        return none
    extra = None if weights is None else np.asarray(weights, float)[near]
    fitted = _fit(q, o, kind, seg_a, seg_b, seg_off, fp, lane, none, behind=min_x < 0.0, extra=extra, retry=retry)
    if not fitted.valid or fitted.inliers.sum() < 0.5 * len(q):
        # Facing the other way puts the yellow line on our right, the white on our left,
        # and no pose in our lane explains most of what we see.
        close = q[:, 0] <= fp["wrong_way_range_m"]  # far lines may belong to other roads
        y_pts, w_pts = q[close & (kind == YELLOW)], q[close & (kind == WHITE)]
        if len(y_pts) >= 2 and len(w_pts) >= 3 and \
                np.median(y_pts[:, 1]) < np.median(w_pts[:, 1]) - fp["wrong_way_margin_m"]:
            none.status = "wrong_way"
            return none
    if fitted.valid:
        inliers = np.zeros(len(points), bool)
        inliers[np.flatnonzero(near)[fitted.inliers]] = True
        fitted.inliers = inliers
    return fitted


def _fit(q, o, kind, seg_a, seg_b, seg_off, fp, lane, none, behind: bool = False,
         extra: Optional[np.ndarray] = None, retry: bool = False) -> LanePose:
    """Vote, then robust refinement; ``none`` (invalid) when the points do not agree. ``behind``:
    remembered points lie behind the robot, and the road there gets a curvature of its own. ``retry``:
    start from the map's bends changing curvature ahead of or behind the robot (``_retry_starts``)
    instead of the vote's straight road."""
    mid_x = (seg_a[:, 0] + seg_b[:, 0]) / 2
    seg_w = np.linalg.norm(seg_b - seg_a, axis=1) / (1.0 + (mid_x / fp["near_scale_m"]) ** 2)
    seg_w = np.where(mid_x <= fp["max_point_distance_m"], seg_w, 0.0)
    far = fp["far_white"]
    if far:
        # A white edge may be the road's far side (the other lane's white line) instead of our own: on a
        # right bend it is the only white in view. Each white segment votes both ways; each white point
        # is fitted as whichever of the two its pose puts it nearer to.
        white_seg = seg_off != lane["yellow_m"]
        seg_a, seg_b = np.concatenate((seg_a, seg_a[white_seg])), np.concatenate((seg_b, seg_b[white_seg]))
        seg_off = np.concatenate((seg_off, seg_off[white_seg] + lane["far_white_shift_m"]))
        seg_w = np.concatenate((seg_w, seg_w[white_seg]))
    x = vote(seg_a, seg_b, seg_off, seg_w, fp)
    if x is None:
        return none
    w = 1.0 / (1.0 + (q[:, 0] / fp["near_scale_m"]) ** 2) * (1.0 if extra is None else extra)
    w = np.where(kind == YELLOW, w * fp["yellow_weight"], w)
    # Straight-road votes miss on curves, so try each curvature the map has and keep
    # the fit that explains the most points (a truncated-square robust cost).
    # With the road behind the robot in view too (remembered), a bend can start or end under it:
    # start from each pair of (ahead, behind) curvatures the map has.
    starts = fp["bend_starts"] if behind else [[k0] for k0 in fp["curvature_starts"]]
    best = None
    o_far = np.where(kind == WHITE, o + lane["far_white_shift_m"], o) if far else None

    def far_readable(e, phi):
        """Whether a white point may be the far edge under pose (e, phi) (arrays too): see ``nearer``."""
        return (e <= lane["yellow_m"] - FAR_WHITE_MARGIN_M) & (np.abs(phi) <= FAR_WHITE_MAX_HEADING)

    def nearer(xk):
        """(Each white point's offset, the residuals with it): our edge's, or the far edge's where the pose
        puts it nearer that. Not for a pose near or past the yellow line: facing against the lane, the white
        on our left would be taken for the far edge of a road we drove in the wrong lane of. Nor for a pose
        turned far from the lane: there the far edge explained a white line with the robot 64 deg off
        (closed loop, robotarium2 and loop_dyn_duckiebots seed 11: confident estimates that steered it over
        the lines)."""
        r_own = _residuals(q, o, xk)
        if o_far is None or not far_readable(xk[0], xk[1]):
            return o, r_own
        r_far = _residuals(q, o_far, xk)
        far_nearer = np.abs(r_far) < np.abs(r_own)
        return np.where(far_nearer, o_far, o), np.where(far_nearer, r_far, r_own)

    def nearer_all(xs):
        """``nearer``'s residuals for (S, 5) poses at once (the retry's starts)."""
        r_own = _two_piece_residuals(q, o, xs)
        if o_far is None:
            return r_own
        r_far = _two_piece_residuals(q, o_far, xs)
        readable = far_readable(xs[:, 0], xs[:, 1])
        return np.where(readable[:, None] & (np.abs(r_far) < np.abs(r_own)), r_far, r_own)

    if retry:
        starts = _retry_starts(x, fp["retry_starts"], lane, nearer_all, w, fp["gate_m"])
    else:
        starts = [np.array([x[0], x[1], *ks], dtype=float) for ks in starts]
    free = [0, 1, 4] if retry else None  # the map's bends keep their curvature; where they change is fitted
    for xk in starts:
        ok, r = nearer(xk)
        for gate in fp["gates_m"]:
            keep = np.abs(r) <= gate
            if keep.sum() < fp["min_points"]:
                break
            xk = _solve(q[keep], ok[keep], w[keep], xk, fp, free=free)
            ok, r = nearer(xk)
        cost = float(np.sum(w * np.minimum(r ** 2, fp["gate_m"] ** 2)) + np.sum((fp["curvature_prior"] * xk[2:4]) ** 2))
        if best is None or cost < best[0]:
            best = (cost, xk, r)
    _, x, r = best
    keep = np.abs(r) <= fp["gate_m"]
    if keep.sum() < fp["min_points"]:
        return none
    rms = float(np.sqrt(np.average(r[keep] ** 2, weights=w[keep])))
    kinds_in = set(kind[keep].tolist())
    both = kinds_in == {YELLOW, WHITE}
    e, phi = float(x[0]), float(x[1])
    if abs(e) > lane["width_m"]:
        none.status = "off_road"
        return none
    confidence = (1.0 - math.exp(-keep.sum() / 12.0)) * math.exp(-(rms / 0.02) ** 2) * (1.0 if both else 0.6)
    # Ahead of the foot point the curvature is x[2] unless a two-piece fit changes it there (x[4] > 0);
    # a four-parameter fit's x[3] is the road behind us.
    changes_ahead = len(x) == 5 and x[4] > 0.0
    return LanePose(True, "ok" if both else "one_line", e, phi, curvature=float(x[2]),
                    curvature_ahead=float(x[3] if changes_ahead else x[2]),
                    change_ahead_m=float(x[4]) if changes_ahead else 0.0, confidence=float(confidence), rms_m=rms,
                    inliers=keep, yellow_points=none.yellow_points, white_points=none.white_points)
