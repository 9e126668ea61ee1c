"""The planner process over a real router: commands answer frames, trackers hot-swap, the watchdog stops,
and nothing moves before CameraInfo says where the camera sits."""

from __future__ import annotations

import sys
import time

import pytest

from shared import keys, schema
from shared.bus import Node
from tests.planner_scenario import camera_info

FRAME = 1.0 / 30.0


class Driver:
    """Plays sim, lane and trackers in lockstep: targets, then the lane frame, then waits for the Command."""

    def __init__(self, router):
        self.router = router
        self.node = Node("test-driver", router.args(), handle_signals=False).__enter__()
        self.lane = self.node.publisher(keys.LANE)
        self.infos = self.node.publisher(keys.CAMERA_INFO)
        self.cmds = self.node.subscribe(keys.PLANNER_CMD)
        self.states = self.node.subscribe(keys.PLANNER_STATE)
        self.trackers: dict[str, tuple[Node, object]] = {}
        self.seq = 0
        self.last_state: schema.PlannerState | None = None

    def start_tracker(self, name: str) -> None:
        # A tracker is a node named tracker/<name>: its liveliness token is what the planner watches.
        node = Node(f"tracker/{name}", self.router.args(), handle_signals=False).__enter__()
        self.trackers[name] = (node, node.publisher(keys.TRACKER_TARGET, tracker=name))

    def kill_tracker(self, name: str) -> None:
        node, _ = self.trackers.pop(name)
        node.close()

    def wait_for_planner(self, timeout: float = 20.0, camera: bool = True) -> None:
        """Until the planner is up; then, as the sim does at the start, the camera's CameraInfo."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.node.alive(keys.alive_key("planner"), timeout=0.5):
                time.sleep(0.5)  # let its subscriptions reach the router
                if camera:
                    self.infos.put(camera_info())
                return
            time.sleep(0.1)
        raise AssertionError("planner did not come up")

    def frame(self, distance: float | None = 0.6, lane_valid: bool = True) -> schema.Command:
        stamp = self.seq * FRAME
        for name, (_, pub) in self.trackers.items():
            found = distance is not None
            pub.put(schema.Target(seq=self.seq, stamp=stamp, tracker=name, found=found, distance_m=distance or 0.0,
                                  confidence=0.9 if found else 0.0))
        self.lane.put(schema.LaneEstimate(seq=self.seq, stamp=stamp, valid=lane_valid, confidence=0.9))
        cmd = self.wait_cmd(self.seq)
        self.seq += 1
        self.drain_states()
        return cmd

    def wait_cmd(self, seq: int, timeout: float = 3.0) -> schema.Command:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            got = self.cmds.recv(timeout=0.1)
            if got is not None and got.msg.seq == seq:
                return got.msg
        raise AssertionError(f"no Command answered frame {seq}")

    def drain_states(self) -> None:
        # A changed state is published right after the Command: a short wait catches it.
        while (got := self.states.recv(timeout=0.02)) is not None:
            self.last_state = got.msg

    def state(self) -> schema.PlannerState:
        # No waiting here: a wait without lane frames would trip the planner's lane watchdog.
        self.drain_states()
        return self.last_state

    def close(self) -> None:
        for name in list(self.trackers):
            self.kill_tracker(name)
        self.node.close()


def _planner_and_driver(router, spawn, camera: bool):
    planner = spawn([sys.executable, "-m", "services.planner", "--policy", "prefer=aruco,aruco_b"], "planner",
                    env=router.env)
    d = Driver(router)
    d.planner_output = planner.output
    try:
        d.wait_for_planner(camera=camera)
        yield d
    finally:
        d.close()
        assert planner.alive(), f"planner died:\n{planner.output()[-3000:]}"
        assert "Traceback" not in planner.output(), planner.output()[-3000:]


@pytest.fixture
def driver(router, spawn):
    yield from _planner_and_driver(router, spawn, camera=True)


@pytest.fixture
def driver_without_camera(router, spawn):
    yield from _planner_and_driver(router, spawn, camera=False)


def test_tracker_hot_swap_stop_and_resume(driver):
    driver.start_tracker("aruco")
    driver.start_tracker("aruco_b")
    time.sleep(0.3)
    cmds = [driver.frame() for _ in range(20)]
    assert [c.seq for c in cmds] == list(range(20))  # one Command per frame, answering it
    assert cmds[-1].linear_mps > 0.05
    st = driver.state()
    assert (st.state, st.tracker) == ("FOLLOWING", "aruco")
    assert st.trackers_alive == ["aruco", "aruco_b"]

    # The tracker in use dies: the planner takes the other one without a single stopped frame.
    driver.kill_tracker("aruco")
    cmds = [driver.frame() for _ in range(20)]
    assert min(c.linear_mps for c in cmds) > 0.05, [round(c.linear_mps, 3) for c in cmds]
    st = driver.state()
    assert (st.state, st.tracker, st.trackers_alive) == ("FOLLOWING", "aruco_b", ["aruco_b"])

    # Both gone: stopped for stale inputs within the watchdog time (0.3 s = 9 frames, plus one of slack).
    driver.kill_tracker("aruco_b")
    cmds = [driver.frame() for _ in range(15)]
    first_stop = next(i for i, c in enumerate(cmds) if c.linear_mps == 0.0)
    assert first_stop <= 10
    assert all(c.linear_mps == 0.0 and c.angular_radps == 0.0 for c in cmds[first_stop:])
    st = driver.state()
    assert (st.state, st.reason, st.tracker) == ("STOPPED", "inputs_stale", "")

    # One comes back: following resumes.
    driver.start_tracker("aruco")
    time.sleep(0.3)
    cmds = [driver.frame() for _ in range(20)]
    assert cmds[-1].linear_mps > 0.05
    st = driver.state()
    assert (st.state, st.tracker) == ("FOLLOWING", "aruco")


def test_lane_watchdog_stops_the_robot_and_odd_input_is_survived(driver):
    driver.start_tracker("aruco")
    time.sleep(0.3)
    for _ in range(15):
        cmd = driver.frame()
    assert cmd.linear_mps > 0.05
    # Lane frames stop: within about the watchdog time a stop Command comes, answering the last frame.
    t0 = time.monotonic()
    got = driver.cmds.recv(timeout=2.0)
    assert got is not None and time.monotonic() - t0 < 1.0
    assert (got.msg.linear_mps, got.msg.angular_radps, got.msg.seq) == (0.0, 0.0, driver.seq - 1)
    st = driver.state()
    assert (st.state, st.reason) == ("STOPPED", "inputs_stale")

    # Garbage on its inputs is counted and dropped; the planner goes on answering.
    session = driver.node.session
    session.put(keys.LANE.key(), b"\x00not msgpack")
    session.put(keys.TRACKER_TARGET.key(tracker="aruco"), b"\xc1")
    session.put(keys.LANE.key(), schema.encode(schema.Target(tracker="x", found=False)))  # wrong type
    time.sleep(0.2)
    # Odd but valid values: huge distance, extreme angles, a stop line at 0 m.
    stamp = driver.seq * FRAME
    driver.trackers["aruco"][1].put(schema.Target(seq=driver.seq, stamp=stamp, tracker="aruco", found=True,
                                                   distance_m=1e6, bearing_rad=1e3, yaw_rad=-1e3, confidence=1.0))
    driver.lane.put(schema.LaneEstimate(seq=driver.seq, stamp=stamp, valid=True, lateral_offset_m=50.0,
                                        heading_rad=7.0, confidence=1.0, stop_line_distance_m=0.0))
    cmd = driver.wait_cmd(driver.seq)
    assert abs(cmd.angular_radps) <= schema.MAX_OMEGA_RADPS and abs(cmd.linear_mps) <= schema.MAX_SPEED_MPS
    driver.seq += 1
    for _ in range(10):
        cmd = driver.frame()
    assert cmd.seq == driver.seq - 1


def test_without_camera_info_every_frame_is_answered_with_a_stop_until_it_comes(driver_without_camera):
    driver = driver_without_camera
    driver.start_tracker("aruco")
    time.sleep(0.3)
    cmds = [driver.frame() for _ in range(10)]
    assert [c.seq for c in cmds] == list(range(10))  # still one Command per frame ...
    assert all(c.linear_mps == 0.0 and c.angular_radps == 0.0 for c in cmds)  # ... and each a stop
    st = driver.state()
    assert (st.state, st.reason) == ("STOPPED", "inputs_stale")
    assert "no CameraInfo" in driver.planner_output()
    driver.infos.put(camera_info())
    cmds = [driver.frame() for _ in range(20)]
    assert cmds[-1].linear_mps > 0.05
    assert driver.state().state == "FOLLOWING"
    assert "CameraInfo: camera 0.066 m ahead of the axle" in driver.planner_output()
