"""Routes around static objects (services/sim/route.py), on a hand-made lane graph.

route.py is plain numpy, so these run in the main environment; the same code on
real maps is checked in the sim's environment by tests/test_sim_core.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from services.sim.route import LaneGraph, Obstacle, RouteError, distance_to_polygon, plan


def _curve(a, b, bend=None):
    """A cubic from planar a to planar b (straight, or through the corner ``bend``) as sim [x, 0, z] points."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c1, c2 = (a + (b - a) / 3, a + 2 * (b - a) / 3) if bend is None else (np.asarray(bend, float),) * 2
    return [[p[0], 0.0, -p[1]] for p in (a, c1, c2, b)]


def _graph() -> LaneGraph:
    """A -> B -> intersection (STRAIGHT to D, or LEFT to F); D and F run on, one tile each."""
    tiles = [
        {"coords": (0, 0), "kind": "straight", "curves": [_curve((0, 0), (1, 0))]},
        {"coords": (1, 0), "kind": "straight", "curves": [_curve((1, 0), (2, 0))]},
        {"coords": (2, 0), "kind": "4way", "curves": [_curve((2, 0), (3, 0)),
                                                      _curve((2, 0), (2.5, 0.5), bend=(2.5, 0))]},
        {"coords": (3, 0), "kind": "straight", "curves": [_curve((3, 0), (4, 0))]},
        {"coords": (2, 1), "kind": "straight", "curves": [_curve((2.5, 0.5), (2.5, 1.5))]},
    ]
    return LaneGraph(tiles, tile_size=1.0)


def _box(cx, cy, half=0.05):
    return np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half], [cx - half, cy + half]])


def _seg(graph, tile):
    return graph.by_tile[tile][0]


def test_distance_to_polygon_is_zero_inside_and_euclidean_outside():
    square = _box(0.0, 0.0, half=1.0)
    d = distance_to_polygon(np.array([[0.0, 0.0], [3.0, 0.0], [2.0, 2.0], [-1.0, 0.5]]), square)
    np.testing.assert_allclose(d, [0.0, 2.0, np.sqrt(2.0), 0.0], atol=1e-12)
    # the corner order (clockwise or not) must not matter
    np.testing.assert_allclose(distance_to_polygon(np.array([[0.2, 0.1]]), square[::-1]), [0.0])


def test_an_object_on_the_lane_blocks_it_and_the_lanes_that_can_only_lead_into_it():
    graph = _graph()
    graph.block([Obstacle("barrier at (3.50, 0.00)", _box(3.5, 0.02))], clearance_m=0.11)
    d, straight, left = _seg(graph, (3, 0)), graph.by_tile[(2, 0)][0], graph.by_tile[(2, 0)][1]
    assert not graph.drivable(d) and graph.blocked[id(d)].name.startswith("barrier")
    assert not graph.drivable(straight)  # its only way on is the blocked lane
    assert graph.drivable(left) and graph.drivable(_seg(graph, (1, 0)))  # a way round is left
    assert graph.blocker(straight).name == "barrier at (3.50, 0.00)"


def test_an_object_beside_the_lane_beyond_the_clearance_blocks_nothing():
    graph = _graph()
    graph.block([Obstacle("sign", _box(3.5, 0.20))], clearance_m=0.11)  # 0.15 m from the lane centre
    assert graph.blocked == {}
    assert all(graph.drivable(seg) for seg in graph.segments)


@pytest.mark.parametrize("seed", range(6))
def test_random_routes_take_the_open_way_at_the_intersection(seed):
    graph = _graph()
    graph.block([Obstacle("barrier", _box(3.5, 0.0))], clearance_m=0.11)
    path = plan(graph, _seg(graph, (0, 0)), "random:1", np.random.default_rng(seed))
    assert path.turns == ["LEFT"]
    assert all(graph.drivable(seg) for seg in path.segments)


def test_without_obstacles_both_ways_are_chosen():
    graph = _graph()
    turns = {plan(graph, _seg(graph, (0, 0)), "random:1", np.random.default_rng(seed)).turns[0] for seed in range(20)}
    assert turns == {"LEFT", "STRAIGHT"}


def test_a_route_asking_for_the_blocked_way_names_the_object():
    graph = _graph()
    graph.block([Obstacle("barrier at (3.50, 0.00)", _box(3.5, 0.0))], clearance_m=0.11)
    with pytest.raises(RouteError, match=r"STRAIGHT .*blocked by barrier at \(3.50, 0.00\).*open turns there: LEFT"):
        plan(graph, _seg(graph, (0, 0)), "S", np.random.default_rng(0))


def test_when_every_way_is_blocked_the_lanes_before_are_dead_and_the_error_says_why():
    graph = _graph()
    graph.block([Obstacle("barrier", _box(3.5, 0.0)), Obstacle("duckie", _box(2.5, 1.0))], clearance_m=0.11)
    assert not any(graph.drivable(seg) for seg in graph.segments)
    with pytest.raises(RouteError, match="blocked by"):
        plan(graph, _seg(graph, (0, 0)), "random:1", np.random.default_rng(0))


def test_a_lane_that_just_ends_is_not_dead():
    graph = _graph()
    graph.block([], clearance_m=0.11)
    assert graph.drivable(_seg(graph, (3, 0)))  # no way on, but nothing in the way either


def _dead_end_graph() -> LaneGraph:
    """A -> B -> intersection X: STRAIGHT to C and on into a lane that ends; LEFT to L -> intersection Y, whose
    two ways both come back round to A (a loop), so only LEFT leads on to more turns."""
    tiles = [
        {"coords": (0, 0), "kind": "straight", "curves": [_curve((0, 0), (1, 0))]},
        {"coords": (1, 0), "kind": "straight", "curves": [_curve((1, 0), (2, 0))]},
        {"coords": (2, 0), "kind": "4way", "curves": [_curve((2, 0), (3, 0)),
                                                      _curve((2, 0), (2.5, 0.5), bend=(2.5, 0))]},
        {"coords": (3, 0), "kind": "straight", "curves": [_curve((3, 0), (4, 0))]},  # the dead end
        {"coords": (2, 1), "kind": "straight", "curves": [_curve((2.5, 0.5), (2.5, 1.5))]},
        {"coords": (2, 2), "kind": "4way", "curves": [_curve((2.5, 1.5), (0, 2.0), bend=(2.5, 2.0)),
                                                      _curve((2.5, 1.5), (0, 1.5), bend=(2.5, 1.5))]},
        {"coords": (-1, 2), "kind": "straight", "curves": [_curve((0, 2.0), (0, 0.0), bend=(-0.5, 1.0))]},
        {"coords": (-1, 1), "kind": "straight", "curves": [_curve((0, 1.5), (0, 0.0), bend=(-0.3, 0.7))]},
    ]
    return LaneGraph(tiles, tile_size=1.0)


def test_choices_ahead_counts_the_turns_a_drive_can_still_take_and_loops_reach_the_cap():
    graph = _dead_end_graph()
    assert graph.choices_ahead(_seg(graph, (3, 0)), 10) == 0  # the lane that ends
    assert graph.choices_ahead(_seg(graph, (0, 0)), 10) == 10  # round the loop through X and Y for ever
    assert graph.choices_ahead(_seg(graph, (0, 0)), 3) == 3


@pytest.mark.parametrize("seed", range(12))
def test_random_routes_never_turn_into_a_dead_end_with_turns_left(seed):
    graph = _dead_end_graph()
    path = plan(graph, _seg(graph, (0, 0)), "random:5", np.random.default_rng(seed))
    # The old walk chose STRAIGHT at X half the time and ran out of road; the tail may add a free turn, and the
    # last turn may go into the dead end (no turn is left to take there).
    assert len(path.turns) >= 5


def test_a_start_from_which_no_route_has_the_turns_says_so_in_one_line():
    graph = _graph()  # one intersection, then lanes that end
    with pytest.raises(RouteError, match=r"no route of 3 turns from tile \(0, 0\).*at most 1 intersections"):
        plan(graph, _seg(graph, (0, 0)), "random:3", np.random.default_rng(0))
