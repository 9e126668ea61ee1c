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
