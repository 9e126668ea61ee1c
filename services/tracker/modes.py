"""The table of tracker modes: what ``python -m services.tracker MODE`` can run.

Each mode owns three things, so adding one touches only its entry,
its module and its group in defaults.yaml:
- a factory, ``"module:callable"``, building the estimator from the mode's
  defaults.yaml group; imported only when that mode runs, so an ArUco tracker
  never loads a neural runtime;
- its command-line options, each a shorthand for one key of that group
  (``--marker-id`` is ``aruco.marker_id``);
- its ``threads`` group (threads.py), which the node applies before building it.
"""

from __future__ import annotations

import argparse
import importlib
from dataclasses import dataclass
from typing import Any, Callable, Optional

from services.tracker.estimator import Estimator
from services.tracker.threads import Threads


@dataclass(frozen=True)
class Option:
    flag: str  # e.g. "--marker-id"
    key: str  # the key it sets in the mode's group, e.g. "marker_id"
    type: Callable[[str], Any]
    help: str


@dataclass(frozen=True)
class Mode:
    name: str
    factory: str  # "module:callable", callable(the mode's group) -> Estimator
    options: tuple[Option, ...] = ()
    doc: str = ""
    detects_objects: bool = False  # it also publishes everything it saw on tracker.objects
    uses_motion: bool = False  # it hears our commands (planner.cmd) for its prediction (ego_motion.py)

    def dest(self, option: Option) -> str:
        return f"{self.name}.{option.key}"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        group = parser.add_argument_group(f"{self.name} mode", self.doc or None)
        for option in self.options:
            group.add_argument(option.flag, dest=self.dest(option), type=option.type, default=None,
                               metavar=option.key.upper(),
                               help=f"{option.help} ({self.dest(option)})")

    def overrides(self, args: argparse.Namespace) -> dict:
        """The keys of this mode's group that its options set on this command line."""
        values = {option.key: getattr(args, self.dest(option), None) for option in self.options}
        return {key: value for key, value in values.items() if value is not None}

    def build(self, group: dict) -> Estimator:
        """The estimator from this mode's defaults.yaml group, after setting the
        process-wide OpenCV threads from its ``threads``. The factory gets the whole
        group: a neural mode reads ``threads`` again for its own session."""
        Threads.from_params(group.get("threads")).apply_opencv()
        module, _, attr = self.factory.partition(":")
        make: Any = importlib.import_module(module)
        for part in attr.split("."):
            make = getattr(make, part)
        return make(dict(group))


MODES: dict[str, Mode] = {mode.name: mode for mode in (
    Mode("aruco", "services.tracker.aruco:ArucoEstimator.from_params", doc="the leader's rear ArUco marker",
         options=(Option("--marker-id", "marker_id", int, "ArUco id to follow"),
                  Option("--marker-size", "marker_size_m", float, "marker side in metres"))),
    Mode("dolo", "services.tracker.dolo:DoloEstimator.from_params", detects_objects=True, uses_motion=True,
         doc="DOLO, the ONNX detector with distance and rotation heads; the leader by association",
         options=(Option("--model", "model", str, "the exported model (.onnx)"),
                  Option("--conf", "conf_threshold", float, "detection score threshold"))),
)}


def add_arguments(parser: argparse.ArgumentParser, table: Optional[dict[str, Mode]] = None) -> None:
    """Every mode's options, each mode in its own group of the help."""
    for mode in (MODES if table is None else table).values():
        mode.add_arguments(parser)


def check_options(name: str, args: argparse.Namespace, table: Optional[dict[str, Mode]] = None) -> None:
    """Raise ValueError when the command line sets an option of a mode other than ``name``."""
    for other in (MODES if table is None else table).values():
        if other.name != name and other.overrides(args):
            flags = ", ".join(o.flag for o in other.options if getattr(args, other.dest(o), None) is not None)
            raise ValueError(f"{flags}: an option of the {other.name} mode, not of {name}")


def mode_params(name: str, params: dict, args: argparse.Namespace, table: Optional[dict[str, Mode]] = None) -> dict:
    """Mode ``name``'s group of the loaded parameters, with its options from the
    command line applied; an option of another mode is an error."""
    table = MODES if table is None else table
    check_options(name, args, table)
    mode = table[name]
    group = dict(params.get(name, {}))
    for key, value in mode.overrides(args).items():
        if key not in group:
            raise ValueError(f"{mode.name}.{key}: set by an option but not in defaults.yaml's {mode.name} group")
        group[key] = value
    return group
