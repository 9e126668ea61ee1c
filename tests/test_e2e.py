"""End to end: sim, lane, two ArUco trackers and the planner, each a process, over a real router.

Lockstep on ETH_small_intersect. The test reads GroundTruth on the bus (the planner never does):
the follower leaves an intersection with the leader's turn and never collides. Then the tracker
in use is killed (the planner switches to the other without stopping), the other too (it stops),
and one is started again (it follows again). No process crashes on the way.
"""

from __future__ import annotations

import time

import pytest

from shared import keys, schema
from shared.bus import Node

pytestmark = pytest.mark.sim

START_TIMEOUT_S = 60.0  # sim import and construction, on a loaded 2-core box
ROUTE = "RLSL"  # from the default start: a right turn first, then a left
TURNS = {"L": "LEFT", "R": "RIGHT", "S": "STRAIGHT"}


class Watch:
    """Every GroundTruth and PlannerState, folded as they arrive."""

    def __init__(self, node: Node, procs: dict):
        self.truths = node.subscribe(keys.SIM_TRUTH, latest_only=False)
        self.states = node.subscribe(keys.PLANNER_STATE, latest_only=False)
        self.procs = procs
        self.truth: schema.GroundTruth | None = None
        self.state: schema.PlannerState | None = None
        self.leader_turns: list[str] = []
        self.follower_turns: list[str] = []
        self.collided = False
        self.state_log: list[schema.PlannerState] = []

    def pump(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            got = self.truths.recv(timeout=0.05)
            if got is not None:
                t = got.msg
                self.truth = t
                self.collided |= t.collision
                for ev in t.events:
                    if ev.kind == "leave":
                        (self.leader_turns if ev.robot == "leader" else self.follower_turns).append(ev.turn)
            while (st := self.states.recv(timeout=0.0)) is not None:
                self.state = st.msg
                self.state_log.append(st.msg)
            for name, proc in self.procs.items():
                assert proc.alive(), f"{name} died:\n{proc.output()[-3000:]}"

    def until(self, what: str, cond, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.pump(0.2)
            if cond():
                return
        state = self.state and (self.state.state, self.state.reason, self.state.tracker)
        raise AssertionError(f"{what}: not within {timeout:.0f} s; follower turns {self.follower_turns}, "
                             f"leader {self.leader_turns}, state {state}\n"
                             f"planner:\n{self.procs['planner'].output()[-2500:]}")


def test_follows_through_an_intersection_and_survives_tracker_swaps(router):
    # The process table's commands, as `duckiefollow up` runs them, on the test's router (stopped with it).
    pipe = router.pipeline
    procs = {
        "sim": pipe.start("sim", ["--map", "ETH_small_intersect", "--seed", "0", "--route", ROUTE,
                                  "--clock", "lockstep", "--no-exit-on-done"]),
        "lane": pipe.start("lane"),
        "aruco": pipe.start("aruco", ["--name", "aruco"]),
        "aruco_b": pipe.start("aruco", ["--name", "aruco_b"], name="aruco_b", node="tracker/aruco_b"),
        "planner": pipe.start("planner", ["--policy", "prefer=aruco,aruco_b"]),
    }
    with Node("test-e2e", router.args(), handle_signals=False) as node:
        w = Watch(node, procs)
        w.until("first frames and a planner that follows", lambda: w.state is not None and w.state.state == "FOLLOWING"
                and set(w.state.trackers_alive) == {"aruco", "aruco_b"}, START_TIMEOUT_S)

        # 1. Through the first intersection with the leader's turn, taken from what the leader did.
        w.until("the follower leaves an intersection", lambda: len(w.follower_turns) >= 1, 90.0)
        assert w.follower_turns[0] == w.leader_turns[0] == TURNS[ROUTE[0]]
        assert not w.collided
        assert "took the default" not in procs["planner"].output(), "the turn came from the fallback, not the leader"

        # 2. Kill the tracker in use while following: the planner takes the other one and keeps moving.
        w.until("following with aruco", lambda: w.state.state == "FOLLOWING" and w.state.tracker == "aruco", 30.0)
        mark = len(w.state_log)
        procs.pop("aruco").stop()
        w.until("the planner uses aruco_b", lambda: w.state.tracker == "aruco_b", 10.0)
        w.pump(3.0)
        after = w.state_log[mark:]
        assert not [s for s in after if s.state == "STOPPED" and s.reason != "leader_too_close"], \
            [(s.state, s.reason, s.tracker) for s in after]
        assert w.truth.follower_speed_mps > 0.05, "still moving on the other tracker"

        # 3. Kill the other one too: the planner stops and the follower comes to rest.
        procs.pop("aruco_b").stop()
        w.until("the planner stops with no tracker", lambda: w.state.state == "STOPPED", 5.0)
        assert w.state.reason == "inputs_stale", w.state.reason
        w.until("the follower stands still", lambda: w.truth.follower_speed_mps < 0.01, 10.0)

        # 4. Start one again: the planner takes it and follows again.
        procs["aruco"] = pipe.start("aruco", ["--name", "aruco"], name="aruco2")
        w.until("the planner moves again", lambda: w.state.state in ("FOLLOWING", "MOVING_IN_LANE",
                                                                      "APPROACHING_INTERSECTION")
                and w.state.tracker == "aruco", 40.0)
        w.until("the follower moves again", lambda: w.truth.follower_speed_mps > 0.05, 10.0)
        w.pump(2.0)
        assert not w.collided
        for name, proc in procs.items():
            assert proc.alive(), f"{name} died:\n{proc.output()[-3000:]}"
