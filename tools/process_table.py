"""The process table: every service the pipeline runs, in one flat list.

The launcher (`duckiefollow up`) starts these; compose.yaml is generated from
them and a test checks the two agree.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Process:
    name: str  # what --services names it by
    module: str  # run as python -m MODULE
    env: str = "main"  # which environment's interpreter: main | sim
    args: tuple[str, ...] = ()
    image: str = "main"  # which Dockerfile builds its container: docker/<image>.Dockerfile
    in_default: bool = True  # part of `duckiefollow up` with no --services
    doc: str = ""


PROCESSES: tuple[Process, ...] = (
    Process("sim", "services.sim", env="sim", image="sim",
            doc="gym-duckietown follower camera, scripted leader with an ArUco marker, ground truth"),
    Process("lane", "services.lane", doc="yellow/white/red line detection and lane pose"),
    Process("aruco", "services.tracker", args=("aruco",), doc="leader pose from its rear ArUco marker"),
    Process("planner", "services.planner", doc="state machine, lane following, gap keeping, turns"),
)

ENVIRONMENTS = {
    # env name: (interpreter inside the repo, override variable)
    "main": (".venv/bin/python", "DUCKIEFOLLOW_PYTHON"),
    "sim": (".venv-sim/bin/python", "DUCKIEFOLLOW_SIM_PYTHON"),
}


def by_name(name: str) -> Process:
    for proc in PROCESSES:
        if proc.name == name:
            return proc
    raise KeyError(f"no service {name!r}; known: {', '.join(p.name for p in PROCESSES)}")


def interpreter(env: str) -> str:
    relative, variable = ENVIRONMENTS[env]
    if os.environ.get(variable):
        return os.environ[variable]
    candidate = REPO / relative
    if candidate.exists():
        return str(candidate)
    if env == "main":
        return sys.executable
    raise FileNotFoundError(
        f"the {env} environment is missing: {candidate} does not exist. Run `make setup` (or set {variable})."
    )


def command(proc: Process, extra: tuple[str, ...] = ()) -> list[str]:
    return [interpreter(proc.env), "-m", proc.module, *proc.args, *extra]
