"""The lane service's fit (services/lane/pose.py) on ground points laid out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from services.lane import pose
from services.lane.detector import DEFAULTS
from shared.params import load_params

PARAMS = load_params(DEFAULTS)
LANE = PARAMS["lane"]


def _right_bend_view(e: float = 0.0):
    """What the camera sees entering a sharp right bend: yellow dash centres, and only the far road edge's white
    tape (both its edges, labelled as the detector labels them: the road-side edge 'outer', the other 'inner').
    The robot sits ``e`` left of the lane centre, straight along it."""
    xs = np.arange(0.12, 0.46, 0.06)
    shift = LANE["far_white_shift_m"]
    yellow = np.column_stack((xs, np.full(len(xs), LANE["yellow_m"] - e)))
    wx = np.arange(0.20, 0.50, 0.02)
    near_edge = np.column_stack((wx, np.full(len(wx), LANE["white_outer_m"] + shift - e)))
    far_edge = np.column_stack((wx, np.full(len(wx), LANE["white_inner_m"] + shift - e)))
    points = np.vstack((yellow, near_edge, far_edge))
    offsets = np.concatenate((np.full(len(yellow), LANE["yellow_m"]), np.full(len(wx), LANE["white_outer_m"]),
                              np.full(len(wx), LANE["white_inner_m"])))
    kinds = np.concatenate((np.full(len(yellow), pose.YELLOW), np.full(2 * len(wx), pose.WHITE)))
    seg_a = np.vstack((yellow - [0.02, 0.0], near_edge[:-1:3], far_edge[:-1:3]))
    seg_b = np.vstack((yellow + [0.02, 0.0], near_edge[1::3], far_edge[1::3]))
    seg_off = np.concatenate((np.full(len(yellow), LANE["yellow_m"]),
                              np.full(len(near_edge[:-1:3]), LANE["white_outer_m"]),
                              np.full(len(far_edge[:-1:3]), LANE["white_inner_m"])))
    return points, offsets, kinds, seg_a, seg_b, seg_off


def _fit(view, **fit):
    return pose.fit_lane(*view, 1.0, {**PARAMS["fit"], **fit}, LANE)


@pytest.mark.parametrize("e", [0.0, -0.03, 0.04])
def test_the_far_road_edge_alone_is_taken_for_what_it_is(e):
    fitted = _fit(_right_bend_view(e))
    assert fitted.valid and fitted.status == "ok"
    assert fitted.lateral_m == pytest.approx(e, abs=0.01) and abs(fitted.heading_rad) < 0.03


def test_taken_for_our_own_edge_the_far_white_outvotes_the_yellow():
    # What the fit did before fit.far_white: no estimate (the robot on the lane centre, 34 % of curve frames
    # in the closed loop), or a lane 0.5 m to the left.
    fitted = _fit(_right_bend_view(), far_white=False)
    assert not fitted.valid or abs(fitted.lateral_m) > 0.1


def _turned(view, heading_rad: float):
    """The same markings seen by a robot turned ``heading_rad`` left of the lane (points rotate the other way)."""
    c, s = np.cos(-heading_rad), np.sin(-heading_rad)
    rot = np.array([[c, -s], [s, c]])
    points, offsets, kinds, seg_a, seg_b, seg_off = view
    return points @ rot.T, offsets, kinds, seg_a @ rot.T, seg_b @ rot.T, seg_off


def test_the_far_edge_is_read_only_for_a_pose_near_the_lanes_direction():
    # In the closed loop the far-edge reading explained white lines with the robot 64 deg off the lane,
    # confidently, and steered it over the lines (robotarium2, loop_dyn_duckiebots seed 11). Within 30 deg
    # it is read; beyond, the white is our own edge again, as before fit.far_white.
    near = _fit(_turned(_right_bend_view(), np.radians(20)))
    assert near.valid and near.heading_rad == pytest.approx(np.radians(20), abs=0.03)
    far = _fit(_turned(_right_bend_view(), np.radians(60)))
    assert not (far.valid and far.heading_rad == pytest.approx(np.radians(60), abs=0.1))


def _bend_entry_view(e: float, heading_rad: float, change_m: float = 0.12):
    """Entering a sharp right bend that begins ``change_m`` ahead of the foot point, with the straight behind
    remembered (points behind the axle): yellow dash centres on the lane's yellow line and the far road edge's
    inner edge, in the robot's frame; the robot ``e`` left of the lane centre, turned ``heading_rad`` left."""
    k = -1.0 / LANE["right_centre_radius_m"]
    shift = LANE["far_white_shift_m"]

    def marking(offset: float, spacing: float, start: float, length: float) -> np.ndarray:
        s = np.arange(start, length, spacing)  # arc length along the lane centre
        straight = s < change_m
        ang = (s - change_m) * k  # turned so far into the bend (negative: right)
        radius = 1.0 / k - offset  # signed: the pivot lies at y = 1/k from the bend's start
        x = np.where(straight, s, change_m + radius * np.sin(ang))
        y = np.where(straight, offset, 1.0 / k - radius * np.cos(ang))
        return np.column_stack((x, y))

    yellow = marking(LANE["yellow_m"], 0.06, -0.22, 0.55)
    white = marking(LANE["white_inner_m"] + shift, 0.02, 0.15, 0.55)
    lane_points = np.vstack((yellow, white))
    # Lane frame -> robot frame: the robot at (0, e), turned by heading_rad.
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    d = lane_points - [0.0, e]
    points = np.column_stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]))
    offsets = np.concatenate((np.full(len(yellow), LANE["yellow_m"]), np.full(len(white), LANE["white_inner_m"])))
    kinds = np.concatenate((np.full(len(yellow), pose.YELLOW), np.full(len(white), pose.WHITE)))
    seen = points[:, 0] > 0.1  # the segments vote from what the camera sees now
    seg_a, seg_b = points[:-1][seen[:-1] & seen[1:]], points[1:][seen[:-1] & seen[1:]]
    same = (kinds[:-1] == kinds[1:])[seen[:-1] & seen[1:]]
    seg_off = offsets[:-1][seen[:-1] & seen[1:]]
    return points, offsets, kinds, seg_a[same], seg_b[same], seg_off[same]


def _fit_behind(view, retry: bool):
    return pose.fit_lane(*view, 1.0, PARAMS["fit"], LANE, min_x=-0.25, retry=retry)


@pytest.mark.parametrize("e, heading_deg, change_m", [(0.0, 0.0, 0.12), (0.02, -6.0, 0.08), (-0.02, 5.0, 0.2)])
def test_a_bend_beginning_ahead_is_fitted_from_the_maps_bends(e, heading_deg, change_m):
    view = _bend_entry_view(e, np.radians(heading_deg), change_m)
    retried = _fit_behind(view, retry=True)
    assert retried.valid
    assert retried.lateral_m == pytest.approx(e, abs=0.01)
    assert np.degrees(retried.heading_rad) == pytest.approx(heading_deg, abs=2.0)
    assert retried.curvature == 0.0  # straight at the robot: the bend is still ahead ...
    assert retried.curvature_ahead == pytest.approx(-1.0 / LANE["right_centre_radius_m"])  # ... the map's right
    assert retried.change_ahead_m == pytest.approx(change_m, abs=0.03)  # bend, where it begins


def test_the_straight_starts_cannot_place_a_bend_beginning_ahead():
    # What the fit did before fit.retry_starts: its one change of curvature lies at the robot, so a bend
    # beginning 8 cm ahead came out as a gentle bend under a robot turned the other way (measured: +12.7 deg
    # for -6 deg, confidence 0.17; in the closed loop such frames read wrong_way, or worse).
    plain = _fit_behind(_bend_entry_view(0.02, np.radians(-6.0), 0.08), retry=False)
    assert not plain.valid or abs(np.degrees(plain.heading_rad) + 6.0) > 10.0
