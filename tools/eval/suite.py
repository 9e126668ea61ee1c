"""Suite files: a list of episodes with defaults at the top and a maps x seeds matrix.

    name: paper6
    description: the six paper maps x 3 seeds, the constant-speed leader
    defaults:                 # every episode starts from these (DEFAULTS below), then its own keys
      route: random:6
      trackers: [aruco]
    matrix:                   # one episode per map and seed, each with the defaults
      maps: [ETH_large_intersect, udem1]
      seeds: [0, 1, 2]
    episodes:                 # and/or episodes spelled out; their keys win over the defaults
      - {map: udem1, seed: 7, route: random:20, id: udem1_long}

Unknown keys are errors that name the key and where it is, so a typo cannot silently
run the default. An episode's ``id`` (default ``<map>_s<seed>``) names its folder in
the run; two episodes with the same id are an error.
"""

from __future__ import annotations

import copy
import fnmatch
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import yaml

from tools import process_table
from tools.process_table import REPO

SUITES_DIR = REPO / "evals"

# Every key an episode may have, with its default. The leader's keys are the sim's own (services/sim/defaults.yaml
# "leader"), passed as --set leader.KEY=VALUE; the clock's rate is the sim's camera.frame_rate.
DEFAULTS: dict[str, Any] = {
    "map": None,  # required
    "seed": 0,
    "route": "random:6",  # the sim's --route: turns (LSRL), random:N, or "" for none
    "free_route_fallback": True,  # a map with no intersection on its roads runs a free route instead (as follow.py)
    "free_frames": 1800,  # ... that long (60 s at 30 frames per sim second)
    "trackers": ["aruco"],  # tracker services of the process table
    "policy": "",  # the planner's --policy (prefer=NAME,... | fuse); "": the planner's own default
    "clock": "lockstep",  # lockstep | realtime
    "rate": 30.0,  # frames per second (realtime: per wall second)
    "max_frames": 4500,  # cap per episode (150 s of sim time at 30 frames/s)
    "timeout_s": 900.0,  # wall-clock cap per episode
    "gap_m": None,  # the sim's initial gap; None: the sim's default
    "leader": {},  # e.g. {speed_mps: 0.2, stop_line_pause_s: 1.0, stop_every_s: 12, speed_change_every_s: 6}
    "sim_set": {},  # any other sim parameter, KEY: VALUE as --set KEY=VALUE
    "planner_set": {},  # planner parameters, as --set KEY=VALUE
    "lane_set": {},  # lane service parameters, as --set KEY=VALUE (e.g. memory.enabled: false)
    # camera frames recorded: every Nth seq (0: none), resized by scale, as JPEG of quality
    "frames": {"every": 10, "scale": 0.5, "quality": 80},
    "id": None,
}
LEADER_KEYS = {"speed_mps", "accel_mps2", "stop_line_pause_s", "stop_every_s", "stop_duration_s",
               "speed_change_every_s", "speed_jitter", "color"}
FRAME_KEYS = {"every", "scale", "quality"}
CLOCKS = ("lockstep", "realtime")


class SuiteError(ValueError):
    """A suite file that cannot be run; the message names the file, the episode and the key."""


@dataclass
class Suite:
    name: str
    path: Path
    description: str
    episodes: list[dict]

    def select(self, pattern: Optional[str]) -> list[dict]:
        """Episodes whose id matches a glob pattern (comma-separated patterns: any); None: all."""
        if not pattern:
            return list(self.episodes)
        patterns = [p.strip() for p in pattern.split(",") if p.strip()]
        chosen = [e for e in self.episodes if any(fnmatch.fnmatchcase(e["id"], p) for p in patterns)]
        if not chosen:
            raise SuiteError(f"{self.path}: no episode id matches {pattern!r} "
                             f"(ids: {', '.join(e['id'] for e in self.episodes[:8])}...)")
        return chosen


def resolve(name_or_path: str) -> Path:
    """A suite by name (evals/NAME.yaml) or by path."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") and path.exists():
        return path
    candidate = SUITES_DIR / f"{name_or_path}.yaml"
    if candidate.exists():
        return candidate
    known = sorted(p.stem for p in SUITES_DIR.glob("*.yaml"))
    raise SuiteError(f"no suite {name_or_path!r}: not a file, and not one of evals/*.yaml ({', '.join(known)})")


def load(name_or_path: str) -> Suite:
    """A suite from its file (by name or path)."""
    path = resolve(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise SuiteError(f"{path}: not valid YAML: {err}") from None
    return from_dict(data, path)


def from_dict(data, path: Path) -> Suite:
    """A suite from its content (``path`` names it in errors and reports); benchmarks build suites this way."""
    if not isinstance(data, dict):
        raise SuiteError(f"{path}: a suite is a mapping with name, defaults, matrix and/or episodes")
    _only(data, {"name", "description", "defaults", "matrix", "episodes"}, f"{path}")
    defaults = _merge(DEFAULTS, data.get("defaults") or {}, f"{path}: defaults")
    specs: list[dict] = []
    matrix = data.get("matrix")
    if matrix:
        _only(matrix, {"maps", "seeds"}, f"{path}: matrix")
        maps, seeds = matrix.get("maps") or [], matrix.get("seeds") or [defaults["seed"]]
        if not maps:
            raise SuiteError(f"{path}: matrix needs maps")
        specs += [_merge(defaults, {"map": m, "seed": s}, f"{path}: matrix") for m in maps for s in seeds]
    for i, episode in enumerate(data.get("episodes") or []):
        if not isinstance(episode, dict):
            raise SuiteError(f"{path}: episodes[{i}] is not a mapping")
        specs.append(_merge(defaults, episode, f"{path}: episodes[{i}]"))
    if not specs:
        raise SuiteError(f"{path}: no episodes (give a matrix or episodes)")
    seen: set[str] = set()
    for spec in specs:
        _check(spec, path)
        if spec["id"] in seen:
            raise SuiteError(f"{path}: two episodes have the id {spec['id']!r}: give one an id of its own")
        seen.add(spec["id"])
    return Suite(name=str(data.get("name") or path.stem), path=path, description=str(data.get("description", "")),
                 episodes=specs)


def _only(data: dict, allowed: set[str], where: str) -> None:
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise SuiteError(f"{where}: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(allowed))})")


def _merge(base: dict, over: dict, where: str) -> dict:
    if not isinstance(over, dict):
        raise SuiteError(f"{where}: expected a mapping, got {over!r}")
    _only(over, set(DEFAULTS), where)
    out = copy.deepcopy(base)
    for key, value in over.items():
        if key in ("leader", "sim_set", "planner_set", "lane_set", "frames") and isinstance(value, dict):
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out


def _check(spec: dict, path: Path) -> None:
    where = f"{path}: episode {spec.get('id') or spec.get('map')} seed {spec.get('seed')}"
    if not spec["map"]:
        raise SuiteError(f"{where}: no map")
    if spec["clock"] not in CLOCKS:
        raise SuiteError(f"{where}: clock {spec['clock']!r} is not one of {', '.join(CLOCKS)}")
    _only(spec["leader"], LEADER_KEYS, f"{where}: leader")
    _only(spec["frames"], FRAME_KEYS, f"{where}: frames")
    if isinstance(spec["trackers"], str):
        spec["trackers"] = [t.strip() for t in spec["trackers"].split(",") if t.strip()]
    if not spec["trackers"]:
        raise SuiteError(f"{where}: no trackers")
    for name in spec["trackers"]:
        try:
            process_table.by_name(name)
        except (KeyError, ValueError) as err:
            raise SuiteError(f"{where}: tracker {name!r}: {err}") from None
    for key in ("seed", "max_frames", "free_frames"):
        if not isinstance(spec[key], int) or spec[key] < 0:
            raise SuiteError(f"{where}: {key} must be a whole number >= 0, got {spec[key]!r}")
    spec["route"] = "" if spec["route"] is None else str(spec["route"])
    spec["id"] = str(spec["id"] or f"{Path(str(spec['map'])).stem}_s{spec['seed']}")


# --- an episode spec as the services' command lines (the runner starts them so; replan reads them back) ---


def sim_arguments(spec: dict, summary: Path, route: str, max_frames: int) -> list[str]:
    """The sim's command line for an episode spec."""
    args = ["--map", str(spec["map"]), "--seed", str(spec["seed"]), "--route", route, "--max-frames", str(max_frames),
            "--clock", spec["clock"], "--rate", str(spec["rate"]), "--exit-on-done", "--summary", str(summary)]
    if spec.get("gap_m") is not None:
        args += ["--gap", str(spec["gap_m"])]
    return args + _sets({f"leader.{key}": value for key, value in spec["leader"].items()}) + _sets(spec["sim_set"])


def planner_arguments(spec: dict) -> list[str]:
    args = ["--policy", spec["policy"]] if spec.get("policy") else []
    return args + _sets(spec["planner_set"])


def lane_arguments(spec: dict) -> list[str]:
    return _sets(spec["lane_set"])


def set_items(values: dict) -> list[str]:
    """A suite's parameter mapping as a service's --set items, KEY=VALUE (each service reads VALUE as YAML)."""
    return [f"{key}={value}" for key, value in values.items()]


def _sets(values: dict) -> list[str]:
    """The same as --set arguments."""
    return [arg for item in set_items(values) for arg in ("--set", item)]
