"""The sim's parameters, read once into one typed struct.

Layers, later ones win: ``services/sim/defaults.yaml``, ``--params FILE``,
``--set key=value``, then the flags (``--seed 3`` sets ``seed``, as
``--set seed=3`` would). The merged tree converts with msgspec into
SimParams, whose groups are the core's own config types (LeaderConfig,
MarkerSpec, AutopilotConfig), so a key the code does not know or a value of
the wrong type stops the sim with an error naming the key.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Optional

import msgspec
import msgspec.inspect

from services.sim.autopilot import AutopilotConfig
from services.sim.leader import LeaderConfig
from services.sim.marker import MarkerSpec
from shared.params import ParamError, load_params

if TYPE_CHECKING:  # world.py loads gym-duckietown: only when a world is built
    from services.sim.world import EpisodeConfig, WorldConfig

DEFAULTS = Path(__file__).with_name("defaults.yaml")


class CameraParams(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    width: int
    height: int
    frame_rate: float  # sim steps per sim second; realtime runs at this rate
    encoding: Literal["bgr8", "jpeg"]
    jpeg_quality: int
    info_every_frames: int


class AutopilotParams(AutopilotConfig, frozen=True, forbid_unknown_fields=True):
    """The autopilot's config and whether it drives the follower at all."""

    enabled: bool = False


class SimParams(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Everything in defaults.yaml, typed; no defaults here, so the YAML is their one home."""

    map: str
    seed: int
    route: Optional[str]  # None (``--set route=``) drives no turns, as "" does
    gap_m: float
    start: str
    free_length_m: float
    obstacle_clearance_m: float
    clock: Literal["lockstep", "realtime"]
    lockstep_timeout_s: float
    stale_command_s: float
    max_frames: int
    exit_on_done: bool
    done_grace_s: float
    domain_rand: bool
    camera: CameraParams
    leader: LeaderConfig
    marker: MarkerSpec
    autopilot: AutopilotParams

    def world_config(self) -> WorldConfig:
        from services.sim.world import WorldConfig

        cam = self.camera
        return WorldConfig(width=cam.width, height=cam.height, frame_rate=cam.frame_rate,
                           domain_rand=self.domain_rand, leader=self.leader, marker=self.marker,
                           autopilot=self.autopilot if self.autopilot.enabled else None)

    def episode_config(self) -> EpisodeConfig:
        from services.sim.world import EpisodeConfig

        return EpisodeConfig(map_name=self.map, seed=self.seed, route=self.route or "", gap_m=self.gap_m,
                             start=self.start, free_length_m=self.free_length_m,
                             obstacle_clearance_m=self.obstacle_clearance_m)


# --- the command line ----------------------------------------------------------------

# flag's argparse dest -> the parameter it sets; a flag not given (None) leaves the parameter to the layers below
FLAG_PARAMS = {
    "map": "map", "seed": "seed", "route": "route", "gap": "gap_m", "start": "start", "clock": "clock",
    "rate": "camera.frame_rate", "width": "camera.width", "height": "camera.height",
    "encoding": "camera.encoding", "max_frames": "max_frames", "exit_on_done": "exit_on_done",
    "lockstep_timeout": "lockstep_timeout_s", "leader_speed": "leader.speed_mps",
    "marker_id": "marker.marker_id", "marker_size": "marker.size_m",
    "autopilot": "autopilot.enabled", "autopilot_noise": "autopilot.noise",
}


def add_param_flags(p: argparse.ArgumentParser) -> None:
    """The flags for the common parameters (each one a key of FLAG_PARAMS)."""
    p.add_argument("--map", help="map name (e.g. ETH_small_intersect) or path to a map YAML")
    p.add_argument("--seed", type=int)
    p.add_argument("--route", help="turns: e.g. LSRL, random:N, or '' for none")
    p.add_argument("--gap", type=float, help="initial gap, follower camera to leader rear (m)")
    p.add_argument("--start", help="auto | i,j | x,y,theta")
    p.add_argument("--clock", choices=("lockstep", "realtime"))
    p.add_argument("--rate", type=float, help="frames per sim second (realtime: per wall second)")
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)
    p.add_argument("--encoding", choices=("bgr8", "jpeg"))
    p.add_argument("--max-frames", type=int, help="exit after this many frames (0: never)")
    p.add_argument("--exit-on-done", action="store_true", default=None,
                   help="exit once the leader has driven its route (and the follower has caught up, or done_grace_s)")
    p.add_argument("--no-exit-on-done", dest="exit_on_done", action="store_false",
                   help="keep running after the route (the default exits)")
    p.add_argument("--lockstep-timeout", type=float, help="longest wait for the Command answering a frame (s)")
    p.add_argument("--leader-speed", type=float, help="leader cruise speed (m/s)")
    p.add_argument("--marker-id", type=int, help="draw this id, not the contract's (tell the tracker too)")
    p.add_argument("--marker-size", type=float, help="marker black square side (m), not the contract's")
    p.add_argument("--autopilot", action="store_true", default=None,
                   help="the follower drives the route itself from ground truth and ignores Commands")
    p.add_argument("--autopilot-noise", type=float, help="wander scale: 0 none, 1 ~4 cm / 0.1 rad/s")


def load(args: argparse.Namespace) -> SimParams:
    """defaults.yaml, then ``--params``, ``--set`` and the flags in ``args``, as SimParams."""
    tree = load_params(DEFAULTS, args.params, args.set)  # an override of a key the YAML lacks fails here
    for dest, param in FLAG_PARAMS.items():
        value = getattr(args, dest)
        if value is not None:
            _put(tree, param, value)
    return from_tree(tree)


def from_tree(tree: dict[str, Any]) -> SimParams:
    try:
        return msgspec.convert(tree, SimParams)
    except msgspec.ValidationError as err:
        raise _param_error(err) from None


def _put(tree: dict[str, Any], dotted: str, value: Any) -> None:
    *groups, key = dotted.split(".")
    for group in groups:
        tree = tree.setdefault(group, {})
    tree[key] = value


def _param_error(err: msgspec.ValidationError) -> ParamError:
    """msgspec's "Expected `int`, got `str` - at `$.camera.width`" as an error naming the parameter."""
    message, _, at = str(err).partition(" - at `$")
    where = at.rstrip("`").lstrip(".")
    field = re.fullmatch(r"Object (contains unknown|missing required) field `(.+)`", message)
    if field:
        key = f"{where}.{field.group(2)}" if where else field.group(2)
        what = "unknown" if field.group(1) == "contains unknown" else "missing"
        return ParamError(f"{what} sim parameter {key!r}")
    if message.startswith("Invalid enum value") and (choices := _choices(where)):
        message += f" (one of {', '.join(map(str, choices))})"
    return ParamError(f"sim parameter {where!r}: {message}" if where else f"sim parameters: {message}")


def _choices(dotted: str) -> tuple:
    """The values a Literal parameter allows, found by its dotted name in SimParams."""
    info = msgspec.inspect.type_info(SimParams)
    for name in dotted.split("."):
        info = next((f.type for f in getattr(info, "fields", ()) if f.name == name), None)
    return getattr(info, "values", ())
