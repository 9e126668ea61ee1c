"""End to end: sim, lane, the ArUco and DOLO trackers and the planner, each a process, over a real router.

Lockstep on ETH_small_intersect. The test reads GroundTruth on the bus (the planner never does):
the follower leaves an intersection with the leader's turn and never collides. Then the trackers
are swapped under it: ArUco killed (the planner goes on with DOLO, the follower's true speed never
drops to zero), ArUco back and DOLO killed (it goes on with ArUco), DOLO back (it rejoins and takes
over when ArUco goes again); last, with no tracker left, it stops. No process crashes on the way, and
every intersection the follower leaves on the way it leaves with the leader's turn.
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
        self.lanes = node.subscribe(keys.LANE, latest_only=False)
        self.procs = procs
        self.truth: schema.GroundTruth | None = None
        self.state: schema.PlannerState | None = None
        self.leader_turns: list[str] = []
        self.follower_turns: list[str] = []
        self.collided = False
        self.state_log: list[schema.PlannerState] = []
        self.speeds: list[float] = []  # the follower's true speed, every GroundTruth
        self.lane_log: list[schema.LaneEstimate] = []
        self.truth_by_seq: dict[int, schema.GroundTruth] = {}

    def pump(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            got = self.truths.recv(timeout=0.05)
            if got is not None:
                t = got.msg
                self.truth = t
                self.truth_by_seq[t.seq] = t
                self.speeds.append(t.follower_speed_mps)
                self.collided |= t.collision
                for ev in t.events:
                    if ev.kind == "leave":
                        (self.leader_turns if ev.robot == "leader" else self.follower_turns).append(ev.turn)
            while (st := self.states.recv(timeout=0.0)) is not None:
                self.state = st.msg
                self.state_log.append(st.msg)
            while (lane := self.lanes.recv(timeout=0.0)) is not None:
                self.lane_log.append(lane.msg)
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


class SpeedLog:
    """The follower's true speed from ``Watch``'s GroundTruth, from a mark on."""

    def __init__(self, w: Watch):
        self.w, self.start = w, len(w.speeds)

    def least(self) -> float:
        return min(self.w.speeds[self.start:], default=float("nan"))


def no_stop_since(w: Watch, mark: int) -> list:
    """The STOPPED states the planner reported since ``mark``, other than for a leader too close."""
    return [(s.seq, s.state, s.reason, s.tracker) for s in w.state_log[mark:]
            if s.state == "STOPPED" and s.reason != "leader_too_close"]


def _num(x) -> str:
    return "-" if x is None else f"{x:+.3f}"


def stops_explained(w: Watch, stops: list) -> str:
    """The stops, with the planner's states, the lane estimates and the truth of the frames before the first,
    the turns so far and the planner's log: what a lane_lost was."""
    if not stops:
        return ""
    first = stops[0][0]
    states = {s.seq: s for s in w.state_log}
    rows = []
    for lane in w.lane_log:
        if first - 150 <= lane.seq <= first:
            t, st = w.truth_by_seq.get(lane.seq), states.get(lane.seq)
            if st is None and lane.seq % 3:
                continue
            truth = (f"truth {t.tile_kind} {t.tile} offset {_num(t.lane_offset_m)} heading {_num(t.lane_heading_rad)}"
                     if t else "no truth")
            state = f"{st.state} {st.reason} {st.tracker} queue {st.queue} gap {_num(st.gap_m)}" if st else ""
            rows.append(f"  {lane.seq}: lane {lane.status} conf {lane.confidence:.2f} "
                        f"off {lane.lateral_offset_m:+.3f} head {lane.heading_rad:+.3f} "
                        f"k {lane.curvature_per_m:+.1f}/{lane.curvature_ahead_per_m:+.1f}"
                        f"@{lane.curvature_change_m:.2f} "
                        f"y/w/r {lane.yellow_segments}/{lane.white_segments}/{lane.red_segments} "
                        f"mem {lane.remembered_points}; {truth}; {state}")
    return (f"stops {stops}; turns: leader {w.leader_turns}, follower {w.follower_turns}\n" + "\n".join(rows)
            + f"\nplanner:\n{w.procs['planner'].output()[-4000:]}")


@pytest.mark.timeout(480)  # four swaps in lockstep with two trackers; about 2-3 min on an idle 2-core box
def test_follows_through_an_intersection_and_survives_tracker_swaps(router):
    # The process table's commands, as `duckiefollow up --services sim,lane,aruco,dolo,planner` runs them, on
    # the test's router (stopped with it): ArUco and DOLO side by side, ArUco preferred.
    pipe = router.pipeline
    procs = {
        "sim": pipe.start("sim", ["--map", "ETH_small_intersect", "--seed", "0", "--route", ROUTE,
                                  "--clock", "lockstep", "--no-exit-on-done"]),
        "lane": pipe.start("lane"),
        "aruco": pipe.start("aruco"),
        "dolo": pipe.start("dolo"),
        "planner": pipe.start("planner", ["--policy", "prefer=aruco,dolo"]),
    }
    with Node("test-e2e", router.args(), handle_signals=False) as node:
        w = Watch(node, procs)
        w.until("first frames and a planner that follows", lambda: w.state is not None and w.state.state == "FOLLOWING"
                and set(w.state.trackers_alive) == {"aruco", "dolo"}, START_TIMEOUT_S)

        # 1. Through the first intersection with the leader's turn, taken from what the leader did.
        w.until("the follower leaves an intersection", lambda: len(w.follower_turns) >= 1, 90.0)
        assert w.follower_turns[0] == w.leader_turns[0] == TURNS[ROUTE[0]]
        assert not w.collided
        assert "took the default" not in procs["planner"].output(), "the turn came from the fallback, not the leader"

        def swap(kill: str, to: str) -> None:
            """Kill tracker ``kill`` while following on it: the planner goes on with ``to`` and the follower
            never stops (its true speed stays above zero from the kill until 3 s after the switch)."""
            w.until(f"following with {kill}", lambda: w.state.state == "FOLLOWING" and w.state.tracker == kill, 40.0)
            mark, speed = len(w.state_log), SpeedLog(w)
            procs.pop(kill).stop()
            w.until(f"the planner uses {to}", lambda: w.state.tracker == to, 10.0)
            w.pump(3.0)
            assert not no_stop_since(w, mark), stops_explained(w, no_stop_since(w, mark))
            assert speed.least() > 0.02, f"the follower stopped for the switch to {to}: least speed {speed.least()}"
            assert kill not in w.state.trackers_alive

        # 2. Kill ArUco mid-route: the planner goes on with DOLO without stopping.
        swap("aruco", "dolo")
        # 3. ArUco back (preferred again); then kill DOLO while ArUco leads: nothing changes for the follower.
        procs["aruco"] = pipe.start("aruco", name="aruco2")
        w.until("the planner takes ArUco again", lambda: w.state.tracker == "aruco", 40.0)
        mark, speed = len(w.state_log), SpeedLog(w)
        procs.pop("dolo").stop()
        w.until("DOLO is gone from the planner's view", lambda: "dolo" not in w.state.trackers_alive, 10.0)
        w.pump(3.0)
        assert not no_stop_since(w, mark), stops_explained(w, no_stop_since(w, mark))
        assert w.state.tracker == "aruco"
        assert speed.least() > 0.02, f"the follower stopped when DOLO died: least speed {speed.least()}"
        # 4. DOLO started again rejoins: alive to the planner, and it takes over when ArUco goes once more.
        procs["dolo"] = pipe.start("dolo", name="dolo2")
        w.until("DOLO rejoins", lambda: "dolo" in w.state.trackers_alive, 40.0)
        swap("aruco", "dolo")

        # 5. Kill the last tracker too: the planner stops and the follower comes to rest.
        procs.pop("dolo").stop()
        w.until("the planner stops with no tracker", lambda: w.state.state == "STOPPED", 5.0)
        assert w.state.reason == "inputs_stale", w.state.reason
        w.until("the follower stands still", lambda: w.truth.follower_speed_mps < 0.01, 10.0)
        assert not w.collided
        # Every intersection the follower left through all the swaps, it left with the leader's turn.
        assert w.follower_turns == w.leader_turns[:len(w.follower_turns)], (w.follower_turns, w.leader_turns)
        for name, proc in procs.items():
            assert proc.alive(), f"{name} died:\n{proc.output()[-3000:]}"
