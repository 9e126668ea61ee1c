"""Starting real processes from tests: each one with a deadline, ended by its pid."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Optional

from tools import ports
from tools.ports import free_port  # noqa: F401 (tests take it from here)

REPO = Path(__file__).resolve().parent.parent
MAIN_PYTHON = sys.executable
SIM_PYTHON = os.environ.get("DUCKIEFOLLOW_SIM_PYTHON", str(REPO / ".venv-sim/bin/python"))


def wait_port(port: int, timeout: float = 10.0) -> None:
    if not ports.wait_port(port, timeout):
        raise TimeoutError(f"nothing listened on 127.0.0.1:{port} within {timeout} s")


class Proc:
    """A child process with its output in a log file, stopped by pid at teardown."""

    def __init__(self, argv: list[str], name: str, log_dir: Path, env: Optional[dict] = None):
        self.name, self.argv = name, argv
        self.log_path = log_dir / f"{name}.log"
        self._log = open(self.log_path, "w")
        full_env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))
        full_env.update(env or {})
        self.popen = subprocess.Popen(argv, cwd=REPO, env=full_env, stdout=self._log, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, start_new_session=True)
        self.pid = self.popen.pid

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        return self.popen.poll() is None

    def stop(self, grace: float = 3.0) -> Optional[int]:
        """SIGTERM, then SIGKILL after ``grace`` s; returns the exit code."""
        if self.popen.poll() is None:
            try:
                os.killpg(self.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self.popen.wait(grace)
            except subprocess.TimeoutExpired:
                os.killpg(self.pid, signal.SIGKILL)
                self.popen.wait(5)
        self._log.close()
        return self.popen.returncode

    def wait(self, timeout: float) -> int:
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.stop()
            raise AssertionError(f"{self.name} did not exit within {timeout} s; output:\n{self.output()[-3000:]}")


def bus_args(endpoint: str, robot: str = "follower") -> argparse.Namespace:
    """Node args that connect a test's own node to the test router."""
    return argparse.Namespace(connect=[endpoint], listen=None, mode="client", cfg=None, robot=robot)
