"""The process table: every service the pipeline runs, in one flat list, and its place in the graph.

Each entry names the topics (from the registry in shared/keys.py) it publishes
and subscribes and the queryables it serves, as a dataflow file does. The
pipeline launcher (tools/pipeline.py, `duckiefollow up`) starts these; compose.yaml and the
README's flow diagram (`duckiefollow graph`) are generated from them, and
tests/test_graph.py checks on a running pipeline that each node does what it declares.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Optional

from shared import keys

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
    node: str = ""  # its name on the bus, as in its liveliness token alive/{robot}/{node}; default: name
    publishes: tuple[str, ...] = ()  # topic names (keys.TOPICS)
    subscribes: tuple[str, ...] = ()
    serves: tuple[str, ...] = ()  # queryable names (keys.QUERYABLES)

    @property
    def node_name(self) -> str:
        return self.node or self.name

    def key(self, topic_name: str, robot: str = keys.DEFAULT_ROBOT) -> str:
        """The key expression this process uses for a topic: a tracker fills {tracker} with its own name,
        anyone else subscribes to every tracker."""
        return keys.topic(topic_name).key(robot, tracker=keys.tracker_name_of(self.node_name) or "*")


CAMERA = ("camera.image", "camera.info")

PROCESSES: tuple[Process, ...] = (
    Process("sim", "services.sim", env="sim", image="sim",
            doc="gym-duckietown follower camera, scripted leader with an ArUco marker, ground truth",
            publishes=(*CAMERA, "sim.truth", "sim.episode"), subscribes=("planner.cmd",), serves=("sim.control",)),
    # planner.cmd: our own motion, which moves the markings remembered from earlier frames (services/lane/memory.py).
    Process("lane", "services.lane", doc="yellow/white/red line detection and lane pose",
            publishes=("lane",), subscribes=(*CAMERA, "planner.cmd")),
    Process("aruco", "services.tracker", args=("aruco",), doc="leader pose from its rear ArUco marker",
            node="tracker/aruco", publishes=("tracker.target",), subscribes=CAMERA),
    # Not in the default pipeline: the ArUco tracker alone follows, and two trackers on two cores
    # slow the lockstep sim. `up --services sim,lane,aruco,dolo,planner` runs both.
    Process("dolo", "services.tracker", args=("dolo",), in_default=False,
            doc="leader and obstacles from the DOLO detector (ONNX); the leader by association",
            # planner.cmd: our own motion, for the association's prediction (shared/ego_motion.py).
            node="tracker/dolo", publishes=("tracker.target", "tracker.objects"), subscribes=(*CAMERA, "planner.cmd")),
    # camera.info: the camera's forward offset, which CameraInfo carries; tracker.objects: obstacles ahead.
    Process("planner", "services.planner", doc="state machine, lane following, gap keeping, turns",
            publishes=("planner.cmd", "planner.state"),
            subscribes=("lane", "tracker.target", "tracker.objects", "camera.info")),
)

ENVIRONMENTS = {
    # env name: (interpreter inside the repo, override variable)
    "main": (".venv/bin/python", "DUCKIEFOLLOW_PYTHON"),
    "sim": (".venv-sim/bin/python", "DUCKIEFOLLOW_SIM_PYTHON"),
}


def by_name(name: str) -> Process:
    return keys.named(PROCESSES, name, "service")


def select(names: Optional[str | Iterable[str]] = None) -> list[Process]:
    """The processes named (a comma-separated string or a list), in that order; none: the default pipeline."""
    if not names:
        return [p for p in PROCESSES if p.in_default]
    if isinstance(names, str):
        names = names.split(",")
    return [by_name(n.strip()) for n in names if n.strip()]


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
