"""gym-duckietown, loaded quietly and headless, with our two additions:
maps from a YAML path, and a leader robot whose pose we set.

Import this module only in the sim's environment. Errors a user can fix
(unknown map, no EGL) come out as ``SimSetupError`` with the fix in the text.
"""

from __future__ import annotations

import contextlib
import difflib
import io
import logging
import math
import os

import numpy as np

from services.sim.marker import MarkerQuad, MarkerSpec


class SimSetupError(RuntimeError):
    """The simulator cannot start as asked; the message says how to fix it."""


def _quiet_import():
    """Import gym_duckietown without its banner on stdout and DEBUG on stderr."""
    previous = logging.root.manager.disable
    logging.disable(logging.INFO)  # its loggers log at import time, before we can set levels
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                import gym_duckietown  # noqa: F401  (prints pyglet options, logs its version)
                from gym_duckietown import simulator as gd_simulator
    except ImportError as err:
        raise SimSetupError(f"gym-duckietown is not importable ({err}); run this with the sim environment "
                            f"(.venv-sim/bin/python, created from requirements/sim.txt)") from err
    finally:
        logging.disable(previous)
    for name in list(logging.root.manager.loggerDict):
        if not name.startswith("duckiefollow"):
            logging.getLogger(name).setLevel(logging.WARNING)
    return gd_simulator


gd = _quiet_import()
from duckietown_world.resources import list_maps2  # noqa: E402  (after the quiet import)
from duckietown_world.world_duckietown.pwm_dynamics import get_DB18_nominal  # noqa: E402
from gym_duckietown.collision import generate_corners, generate_norm, intersects  # noqa: E402
from gym_duckietown.objects import DuckiebotObj  # noqa: E402

CAMERA_FORWARD_M = gd.CAMERA_FORWARD_DIST
ROBOT_WIDTH_M = gd.ROBOT_WIDTH
ROBOT_LENGTH_M = gd.ROBOT_LENGTH
DYNAMICS_DELAY_S = 0.15  # what Simulator.reset gives the DB18 model


def known_maps() -> list[str]:
    return sorted(list_maps2())


def resolve_map(name_or_path: str) -> str:
    """A map name the package knows, or an existing YAML path; else SimSetupError."""
    if name_or_path.endswith((".yaml", ".yml")) or os.sep in name_or_path:
        if os.path.isfile(name_or_path):
            return os.path.abspath(name_or_path)
        raise SimSetupError(f"map file not found: {name_or_path}")
    names = known_maps()
    if name_or_path in names:
        return name_or_path
    close = difflib.get_close_matches(name_or_path, names, n=4, cutoff=0.4)
    hint = f"did you mean {', '.join(close)}? " if close else ""
    examples = ", ".join(n for n in ("ETH_small_intersect", "ETH_large_intersect", "udem1", "loop_obstacles",
                                     "regress_4way_adam", "loop_dyn_duckiebots") if n in names)
    raise SimSetupError(f"unknown map {name_or_path!r}: {hint}known maps include {examples} "
                        f"({len(names)} in all), or pass a path to a map YAML")


class DuckietownSim(gd.Simulator):
    """The stock Simulator, able to load a map YAML from any path."""

    def _load_map(self, map_name: str):
        if os.path.isfile(map_name):
            import yaml

            self.map_name = os.path.splitext(os.path.basename(map_name))[0]
            self.map_file_path = map_name
            with open(map_name) as f:
                self.map_data = yaml.safe_load(f)
            self._interpret_map(self.map_data)
        else:
            super()._load_map(map_name)

    def interpret_object(self, objname: str, desc: dict):
        """Place a map object where its map puts it.

        A ``pos: [x, z]`` object (tile units) belongs at ``tile_size * (x, z)``, but
        duckietown_world's get_transform flips z about the grid *width*
        (``W - 1 - z``) while the simulator unflips it about the grid *height*
        (``H - y``): the object lands ``W - 1 - H`` tiles off in z. That is zero
        only on maps one column wider than tall; on a square map such as
        regress_4way_adam (7x7) every object moves one tile down, onto the road.
        Pre-shifting z by ``W - 1 - H`` cancels it. ``pose``/``place``/``attach``
        objects are placed correctly and are left alone.
        """
        if "pos" in desc:
            pos = [float(v) for v in desc["pos"]]
            pos[1] += self.grid_width - 1 - self.grid_height
            desc = {**desc, "pos": pos}
        return super().interpret_object(objname, desc)

    def place_ego(self, pos: np.ndarray, angle: float) -> None:
        """Teleport the follower at rest: its dynamics state restarts there too,
        or the next step would integrate from the old pose."""
        self.cur_pos = np.array([pos[0], 0.0, pos[2]], dtype=float)
        self.cur_angle = float(angle)
        q = self.cartesian_from_weird(self.cur_pos, self.cur_angle)
        import geometry

        v0 = geometry.se2_from_linear_angular(np.array([0.0, 0.0]), 0.0)
        self.state = get_DB18_nominal(delay=DYNAMICS_DELAY_S).initialize(c0=(q, v0), t0=0)
        self.speed = 0.0

    def static_footprints(self) -> list[tuple[str, np.ndarray]]:
        """(name, planar (4, 2) corners) of every object the follower can collide with and that
        does not move: what a route must keep clear of. The leader is not among them."""
        out = []
        for obj in self.objects:
            if _static_collidable(obj):
                corners = np.asarray(obj.obj_corners, dtype=float)  # (4, 2) as (x, z)
                out.append((_object_name(obj), np.stack([corners[:, 0], -corners[:, 1]], axis=1)))
        return out

    def ego_corners(self) -> np.ndarray:
        return gd.get_agent_corners(self.cur_pos, self.cur_angle)

    def ego_collides(self) -> bool:
        return bool(self._collision(self.ego_corners()))

    def ego_collision_with(self) -> str:
        """What the follower's box touches: "leader", "<kind> at (x, y)" (planar), or ""."""
        corners = self.ego_corners()
        norm = generate_norm(corners)
        for obj in self.objects:
            if _static_collidable(obj):
                touches = intersects(corners, obj.obj_corners.T[None], norm, obj.obj_norm[None])
            else:
                touches = obj.check_collision(corners, norm)
            if touches:
                return "leader" if isinstance(obj, LeaderBot) else _object_name(obj)
        return ""

    def ego_off_road(self) -> bool:
        """True when the body centre or a wheel or the nose leaves drivable tiles."""
        pos = gd._actual_center(self.cur_pos, self.cur_angle)
        fwd, right = gd.get_dir_vec(self.cur_angle), gd.get_right_vec(self.cur_angle)
        points = (pos, pos - 0.5 * ROBOT_WIDTH_M * right, pos + 0.5 * ROBOT_WIDTH_M * right,
                  pos + 0.5 * ROBOT_LENGTH_M * fwd)
        return not all(self._drivable_pos(p) for p in points)


def _static_collidable(obj) -> bool:
    """The objects the simulator checks as static collision boxes (Simulator.interpret_object)."""
    return getattr(obj, "static", False) and getattr(obj, "kind", "") != "trafficlight"


def _object_name(obj) -> str:
    """ "barrier at (1.60, -3.07)": kind and planar position, for logs and route errors."""
    return f"{getattr(obj, 'kind', 'object')} at ({obj.pos[0]:.2f}, {-obj.pos[2]:.2f})"


class LeaderBot(DuckiebotObj):
    """A duckiebot object we move ourselves, carrying the rear marker.

    The simulator calls ``step_duckiebot`` on every non-static duckiebot with
    its own lane-following PID; ours does nothing there because the route
    (services.sim.leader) decides the pose, set with ``set_pose``.
    """

    def __init__(self, sim: DuckietownSim, marker: MarkerSpec, color: str = "blue"):
        mesh = gd.get_duckiebot_mesh(color)
        desc = {"kind": "duckiebot", "mesh": mesh, "pos": np.zeros(3), "angle": 0.0, "scale": 1.0,
                "optional": False, "static": False}
        super().__init__(desc, False, gd.SAFETY_RAD_MULT, gd.WHEEL_DIST, gd.ROBOT_WIDTH, gd.ROBOT_LENGTH)
        self.color = (1.0, 1.0, 1.0, 1.0)
        self.marker = marker
        self._quad = MarkerQuad(marker)

    def set_pose(self, pos: np.ndarray, angle: float) -> None:
        self.pos = np.array([pos[0], 0.0, pos[2]], dtype=float)
        self.angle = float(angle)
        self.y_rot = math.degrees(self.angle)
        # The collision box follows the pose, or the follower would hit a ghost.
        self.obj_corners = generate_corners(self.pos, self.min_coords, self.max_coords, self.angle, self.scale)
        self.obj_norm = generate_norm(self.obj_corners)

    def step_duckiebot(self, delta_time, closest_curve_point, objects):
        pass

    def bbox_world(self) -> np.ndarray:
        """(8, 3) corners of the mesh's bounding box in simulator coordinates."""
        lo, hi = self.min_coords * self.scale, self.max_coords * self.scale
        c, s = math.cos(self.angle), math.sin(self.angle)
        out = []
        for x in (lo[0], hi[0]):
            for y in (lo[1], hi[1]):
                for z in (lo[2], hi[2]):
                    out.append([self.pos[0] + c * x + s * z, y, self.pos[2] - s * x + c * z])
        return np.array(out)

    def render_mesh(self, segment: bool, enable_leds: bool):
        super().render_mesh(segment, enable_leds)
        if not segment:
            self._quad.draw(unit_scale=self.scale)


def make_simulator(map_name: str, *, width: int, height: int, frame_rate: float, seed: int,
                   domain_rand: bool = False, max_steps: int = 10**9) -> DuckietownSim:
    resolved = resolve_map(map_name)
    try:
        return DuckietownSim(map_name=resolved, camera_width=width, camera_height=height,
                             frame_rate=frame_rate, seed=seed, domain_rand=domain_rand,
                             max_steps=max_steps)
    except Exception as err:
        text = f"{type(err).__name__}: {err}"
        if any(word in text for word in ("EGL", "egl", "display", "Display", "GLX", "libGL", "OpenGL")):
            raise SimSetupError(
                f"headless OpenGL failed ({text}). The sim renders through EGL with Mesa: install "
                f"libegl1 libegl-mesa0 libgl1-mesa-dri libglu1-mesa (apt-get install ...)") from err
        raise
