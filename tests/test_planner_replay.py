"""Process replay: recorded inputs fed into the planner process alone give the recorded commands.

The fixture comes from `python -m tests.make_planner_replay` (a scripted
leader through a LEFT and a RIGHT intersection). First the camera's CameraInfo
(the scenario's: the sim's camera, 0.066 m ahead of the axle), as the sim sends
it at the start; then the inputs in lockstep, as the sim would: a frame's
Target, its LaneEstimate, then wait for the Command that answers it. Timing
fields (wall_time) are ignored; values must agree within tolerances, and the
planner must take both turns, as it did when recorded.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from shared import keys, schema
from shared.bus import Node
from shared.recording import read_recording
from tests.planner_scenario import camera_info

DATA = Path(__file__).resolve().parent / "data"
V_TOL, OMEGA_TOL = 0.01, 0.05


def load_expected():
    cmds, states = {}, {}
    for rec in read_recording(DATA / "planner_replay_expected.msgpack"):
        msg = rec.decode()
        (cmds if isinstance(msg, schema.Command) else states)[msg.seq] = msg
    return cmds, states


def test_replay_gives_the_recorded_commands(router, spawn):
    planner = spawn([sys.executable, "-m", "services.planner", "--policy", "prefer=aruco"], "planner", env=router.env)
    expected_cmds, expected_states = load_expected()
    with Node("test-replay", router.args(), handle_signals=False) as node:
        cmds_sub = node.subscribe(keys.PLANNER_CMD)
        states_sub = node.subscribe(keys.PLANNER_STATE)
        deadline = time.monotonic() + 20
        while not node.alive(keys.alive_key("planner"), timeout=0.5):
            assert time.monotonic() < deadline, f"planner did not start:\n{planner.output()}"
        time.sleep(0.5)
        session = node.session
        # Put as the inputs are, so it travels ahead of them in the same stream (a publisher of its own
        # could be overtaken by the first frames).
        session.put(keys.CAMERA_INFO.key(), schema.encode(camera_info()))
        got: dict[int, schema.Command] = {}
        for rec in read_recording(DATA / "planner_replay_inputs.msgpack"):
            session.put(rec.key, rec.payload)  # the recorded bytes, as they were on the bus
            if rec.key == keys.LANE.key():
                seq = rec.decode().seq
                end = time.monotonic() + 3.0
                while seq not in got:
                    item = cmds_sub.recv(timeout=0.1)
                    if item is not None:
                        got[item.msg.seq] = item.msg
                    assert time.monotonic() < end, f"no Command for frame {seq}:\n{planner.output()[-2000:]}"
        time.sleep(0.1)
        states = []
        while (item := states_sub.take()) is not None:
            states.append(item.msg)

    assert sorted(got) == sorted(expected_cmds)
    bad = [(s, got[s].linear_mps, e.linear_mps, got[s].angular_radps, e.angular_radps)
           for s, e in expected_cmds.items()
           if abs(got[s].linear_mps - e.linear_mps) > V_TOL or abs(got[s].angular_radps - e.angular_radps) > OMEGA_TOL]
    assert len(bad) <= 0.02 * len(expected_cmds), f"{len(bad)} frames off, first: {bad[:5]}"
    seen = [s.state for s in states]
    for state in ("FOLLOWING", "APPROACHING_INTERSECTION", "TURNING_LEFT", "TURNING_RIGHT"):
        assert state in seen
    assert seen.index("TURNING_LEFT") < seen.index("TURNING_RIGHT")
    assert max(s.intersections_done for s in states) == max(s.intersections_done for s in expected_states.values()) == 2
    # and the recording itself is a follower that moved and turned both ways
    omegas = [c.angular_radps for c in expected_cmds.values()]
    assert max(omegas) > 0.3 and min(omegas) < -0.3
