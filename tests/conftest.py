from __future__ import annotations

import pytest

from tests.procs import MAIN_PYTHON, Proc, bus_args, free_port, wait_port


class Router:
    def __init__(self, proc: Proc, endpoint: str):
        self.proc, self.endpoint = proc, endpoint
        # Children started with this env reach this router and no other.
        self.env = {"DUCKIEFOLLOW_CONNECT": endpoint}

    def args(self, robot: str = "follower"):
        return bus_args(self.endpoint, robot)


@pytest.fixture
def router(tmp_path):
    """A real Zenoh router on a free loopback port, for one test."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = Proc([MAIN_PYTHON, "-m", "tools.router", "--listen", endpoint], "router", tmp_path)
    try:
        wait_port(port)
    except TimeoutError:
        proc.stop()
        raise AssertionError(f"router did not start:\n{proc.output()}")
    yield Router(proc, endpoint)
    proc.stop()


@pytest.fixture
def spawn(tmp_path):
    """spawn(argv, name, env) starts a process that is stopped by pid at teardown."""
    started: list[Proc] = []

    def _spawn(argv, name, env=None) -> Proc:
        proc = Proc(argv, name, tmp_path, env)
        started.append(proc)
        return proc

    yield _spawn
    for proc in reversed(started):
        proc.stop()
