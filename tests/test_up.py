"""`duckiefollow up` with real services: starts them, reports deaths, stops all, leaves no orphan."""

import os
import signal
import sys
import time
from pathlib import Path

from shared import bus, keys
from tests.procs import bus_args, free_port, wait_port


def _children_of(pid: int) -> list[int]:
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                kids.append(int(entry.name))
    return kids


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _start_up(spawn, *args):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    up = spawn([sys.executable, "-m", "tools.cli", "up", "--router", endpoint, *args], "up")
    wait_port(port, 15)
    return up, endpoint


def _wait_alive(endpoint, nodes, timeout=30.0):
    with bus.Node("test", bus_args(endpoint), handle_signals=False) as node:
        deadline = time.monotonic() + timeout
        expected = {keys.alive_key(n) for n in nodes}
        while time.monotonic() < deadline:
            alive = set(node.alive(keys.alive_key("**")))
            if expected <= alive:
                return alive
            time.sleep(0.3)
    raise AssertionError(f"not all of {nodes} came up; alive: {alive}")


def test_up_starts_services_and_ctrl_c_stops_all_within_3_s(spawn):
    up, endpoint = _start_up(spawn, "--services", "lane,aruco,planner")
    _wait_alive(endpoint, ["lane", "tracker/aruco", "planner"])
    children = _children_of(up.pid)
    assert len(children) == 4, up.output()  # router + three services
    started = time.monotonic()
    os.kill(up.pid, signal.SIGINT)
    code = up.wait(10)
    assert time.monotonic() - started < 3.0
    assert code == 0, up.output()
    time.sleep(0.2)
    assert not [pid for pid in children if _running(pid)], "orphans left running"
    out = up.output()
    assert "lane | " in out and "planner | " in out, "output is prefixed per service"


def test_a_service_that_dies_is_reported_loudly_not_restarted(spawn):
    up, endpoint = _start_up(spawn, "--services", "lane,planner", "--lane-args=--no-such-flag")
    _wait_alive(endpoint, ["planner"])
    deadline = time.monotonic() + 20
    while "DIED" not in up.output() and time.monotonic() < deadline:
        time.sleep(0.2)
    out = up.output()
    assert "lane DIED with exit code 2; not restarting it" in out
    assert "--no-such-flag" in out, "the dead service's last lines are shown"
    assert out.count("starting lane") == 1
    os.kill(up.pid, signal.SIGTERM)
    assert up.wait(10) == 1, "a death makes the launcher's exit code non-zero"


def test_children_die_with_a_killed_launcher(spawn):
    up, endpoint = _start_up(spawn, "--services", "planner")
    _wait_alive(endpoint, ["planner"])
    children = _children_of(up.pid)
    os.kill(up.pid, signal.SIGKILL)
    deadline = time.monotonic() + 5
    while any(_running(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [pid for pid in children if _running(pid)]


def test_a_router_port_in_use_is_a_clear_error(spawn, router):
    up = spawn([sys.executable, "-m", "tools.cli", "up", "--services", "planner", "--router", router.endpoint], "up")
    assert up.wait(20) == 2
    assert f"something already listens on {router.endpoint}; stop it or pass --no-router" in up.output()
    assert "starting planner" not in up.output()


def test_unknown_service_is_a_clear_error(spawn, tmp_path):
    up = spawn([sys.executable, "-m", "tools.cli", "up", "--services", "lane,warp_drive"], "up_bad")
    assert up.wait(20) == 2
    assert "no service 'warp_drive'" in up.output() and "known: sim, lane, aruco, dolo, planner" in up.output()
