"""The lane's marking memory (services/lane/memory.py): markings moved by our motion, recalled out of view."""

import math

import numpy as np
import pytest

from services.lane.memory import MarkingMemory, Markings, MemoryParams
from shared.ego_motion import CameraMotion

NOWHERE = lambda xy: np.zeros(len(xy), bool)  # noqa: E731  (a camera that sees nothing)


def marks(points, offset=0.117, kind=0) -> Markings:
    p = np.asarray(points, float).reshape(-1, 2)
    return Markings(p, np.full(len(p), offset), np.full(len(p), kind, np.int8),
                    p[:-1].copy(), p[1:].copy(), np.full(max(len(p) - 1, 0), offset))


def test_points_move_with_our_motion_forward_and_turning():
    memory = MarkingMemory()
    memory.add(marks([[0.3, 0.1], [0.5, 0.1]]))
    memory.move(CameraMotion(0.1, 0.0, 0.0, dt=0.5))
    np.testing.assert_allclose(memory.recall(NOWHERE).points, [[0.2, 0.1], [0.4, 0.1]], atol=1e-12)
    # Turned 90 deg left on the spot: what was ahead is now on our right.
    memory.move(CameraMotion(0.0, 0.0, math.pi / 2, dt=0.1))
    np.testing.assert_allclose(memory.recall(NOWHERE).points, [[0.1, -0.2], [0.1, -0.4]], atol=1e-12)


def test_what_is_in_view_now_is_not_recalled_and_behind_is_cut():
    memory = MarkingMemory(MemoryParams(behind_m=0.25))
    memory.add(marks([[-0.3, 0.1], [-0.1, 0.1], [0.2, 0.1]]))
    memory.move(CameraMotion(0.0, 0.0, 0.0, dt=0.0))
    recalled = memory.recall(lambda xy: xy[:, 0] > 0.07)  # the camera sees the ground from 7 cm ahead
    np.testing.assert_allclose(recalled.points, [[-0.1, 0.1]])


def test_standing_still_remembers_a_frame_once_and_one_point_a_cell():
    memory = MarkingMemory(MemoryParams(keyframe_m=0.03, cell_m=0.03))
    memory.add(marks([[0.2, 0.1]]))
    for _ in range(5):
        memory.move(CameraMotion(0.0, 0.0, 0.0, dt=1 / 30))
        memory.add(marks([[0.2, 0.1]]))
    assert len(memory) == 1
    # Driving on, the same dash seen again lands in the same cell: recalled once, the newest sighting.
    memory.move(CameraMotion(0.04, 0.0, 0.0, dt=0.2))
    memory.add(marks([[0.165, 0.105]]))
    assert len(memory) == 2
    np.testing.assert_allclose(memory.recall(NOWHERE).points, [[0.165, 0.105]])
    # Another marking (a white edge) in the same cell is a point of its own.
    memory.move(CameraMotion(0.04, 0.0, 0.0, dt=0.2))
    memory.add(marks([[0.126, 0.1]], offset=-0.132, kind=1))
    assert sorted(memory.recall(NOWHERE).offsets.tolist()) == [-0.132, 0.117]


def test_forgotten_after_keep_m_of_driving_or_keep_s_or_unknown_motion():
    memory = MarkingMemory(MemoryParams(keep_m=0.5, keep_s=3.0))
    memory.add(marks([[0.3, 0.1]]))
    for _ in range(4):
        memory.move(CameraMotion(0.1, 0.0, 0.0, dt=0.1))
    assert len(memory) == 1
    memory.move(CameraMotion(0.11, 0.0, 0.0, dt=0.1))  # 0.51 m driven
    assert len(memory) == 0

    memory.add(marks([[0.3, 0.1]]))
    memory.move(CameraMotion(0.0, 0.0, 0.0, dt=3.1))  # standing still, but dead reckoning drifts with time
    assert len(memory) == 0

    memory.add(marks([[0.3, 0.1]]))
    memory.move(None)  # no command heard, a stall, a new episode
    assert len(memory) == 0 and len(memory.recall(NOWHERE)) == 0


def test_params_from_the_defaults_file_and_unknown_keys_refused():
    from services.lane.detector import DEFAULTS
    from shared.params import load_params

    params = MemoryParams.from_dict(load_params(DEFAULTS)["memory"])
    assert params.enabled and params.keep_m > 0
    with pytest.raises(ValueError, match="keep_metres"):
        MemoryParams.from_dict({"keep_metres": 1.0})
