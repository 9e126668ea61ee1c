"""The paper's bins: one set of edges, unknown for unusable values, mirror-symmetric."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from shared import bins


@pytest.mark.parametrize("distance, expected", [
    (0.0, 0), (0.24, 0), (0.25, 1), (0.44, 1), (0.45, 2), (0.69, 2), (0.70, 3), (0.99, 3), (1.0, 4), (7.0, 4),
])
def test_distance_bins_run_from_very_close_to_very_far(distance, expected):
    assert bins.distance_bin(distance) == expected


@pytest.mark.parametrize("value", [None, float("nan"), float("inf"), -0.1, "far"])
def test_unusable_values_are_unknown(value):
    assert bins.distance_bin(value) == bins.UNKNOWN
    if value != -0.1:
        assert bins.rotation_bin(value) == bins.UNKNOWN


@pytest.mark.parametrize("yaw_deg, expected", [
    (0, 2), (9.9, 2), (-9.9, 2), (10.5, 1), (29, 1), (31, 0), (120, 0), (-10.5, 3), (-29, 3), (-31, 4), (-120, 4),
])
def test_rotation_bins_run_from_very_left_to_very_right(yaw_deg, expected):
    assert bins.rotation_bin(math.radians(yaw_deg)) == expected
    assert bins.rotation_label(expected) == bins.ROTATION_LABELS[expected]


def test_rotation_bins_mirror_and_wrap():
    for deg in range(-179, 180, 7):
        assert bins.rotation_bin(math.radians(deg)) == 4 - bins.rotation_bin(math.radians(-deg))
    # 355 degrees is -5 the other way round: centre, not very left.
    assert bins.rotation_bin(math.radians(355)) == 2


@pytest.mark.parametrize("yaw_deg, expected", [(175, 2), (-175, 2), (180, 2), (150, 1), (-150, 3), (100, 0),
                                               (-100, 4), (91, 0)])
def test_facing_the_camera_folds_back_across_the_line_of_sight(yaw_deg, expected):
    """No jump at 180 degrees: a robot facing us is binned by which way it is turned."""
    assert bins.rotation_bin(math.radians(yaw_deg)) == expected


def test_label_bins_come_from_the_measurements_where_known():
    assert bins.label_bins({"distance_m": 0.5, "yaw_rad": math.pi, "distance_bin": 4, "rotation_bin": 0}) == (2, 2)
    assert bins.label_bins({"distance_m": None, "yaw_rad": None, "distance_bin": 1, "rotation_bin": 3}) == (1, 3)
    assert bins.label_bins({}) == (bins.UNKNOWN, bins.UNKNOWN)


def test_every_bin_has_a_label_and_numpy_scalars_work():
    np = pytest.importorskip("numpy")
    assert len(bins.DISTANCE_LABELS) == len(bins.DISTANCE_EDGES_M) + 1 == 5
    assert len(bins.ROTATION_LABELS) == 5
    assert bins.distance_bin(np.float32(0.5)) == 2
    assert bins.rotation_bin(np.float32(-1.0)) == 4
    assert bins.distance_label(-1) == "unknown"


def test_bins_import_without_numpy_or_opencv():
    # DOLO's training code and the sim's environment import this module too.
    code = ("import sys; sys.modules['numpy'] = None; sys.modules['cv2'] = None; "
            "from shared import bins; print(bins.distance_bin(0.5))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "2"
