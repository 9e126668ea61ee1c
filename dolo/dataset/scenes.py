"""Scene sampling: where the follower's camera stands and what stands in front of it.

A scene is a follower pose a real follower has (in its lane, on a curve, in an
intersection, with a few cm of lateral offset and some heading wander) plus objects
placed relative to its camera: the marked leader, duckiebots without a marker,
duckies; or nothing, or a camera turned toward things that look like targets but are
not (stop lines, signs, buildings, cones). All randomness comes from the episode's
generator, and every object the scene adds is made the same way whatever ran before
(pools keyed by colour and index), so an episode renders the same on a fresh or a
reused simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from services.sim import simulator as simmod
from services.sim.leader import LeaderConfig
from services.sim.marker import MarkerSpec
from services.sim.route import LaneGraph, distance_to_polygon
from shared import bins
from shared.geometry import wrap_angle

TARGET_KINDS = ("duckiebot", "duckie")
SCENE_WEIGHTS = {"leader": 0.18, "markerless": 0.20, "duckie": 0.15, "mixed": 0.22, "empty": 0.10,
                 "negative": 0.15}
PLACE_WEIGHTS = {"lane": 0.5, "curve": 0.25, "intersection": 0.25}
BOT_COLOURS = ("red", "green", "grey", "blue")
DUCKIE_SCALES = (0.04, 0.053, 0.06)  # the duckie sizes the maps use (6 and 8 cm tall) and one between
RADIUS = {"duckiebot": 0.12, "duckie": 0.045}  # planar clearance between placed objects
OFFSET_SD_M, OFFSET_MAX_M = 0.025, 0.06
WANDER_SD, WANDER_MAX = math.radians(7.0), math.radians(15.0)
FAR_M = 2.2  # the far bin (beyond 1 m) reaches this
HALF_FOV_MARGIN = math.radians(8.0)  # bearings a little past the image edge, for cut-off objects


class PlainBot(simmod.LeaderBot):
    """A duckiebot the sim draws exactly as the leader, without the rear marker."""

    draw_marker = False

    def render_mesh(self, segment: bool, enable_leds: bool):
        simmod.DuckiebotObj.render_mesh(self, segment, enable_leds)


@dataclass
class Placed:
    obj: object
    cls: str  # duckiebot | duckie
    has_marker: bool = False
    leader: bool = False
    obj_xy: np.ndarray | None = None  # planar centre where the scene put it


@dataclass
class Scene:
    kind: str
    xy: np.ndarray  # follower axle centre, planar (x, y = -sim z)
    heading: float
    placed: list[Placed] = field(default_factory=list)


def sim_pos(xy) -> np.ndarray:
    return np.array([float(xy[0]), 0.0, -float(xy[1])])


def set_pose(obj, xy, angle: float) -> None:
    if isinstance(obj, simmod.LeaderBot):
        obj.set_pose(sim_pos(xy), angle)  # moves its collision box too
        return
    obj.pos = sim_pos(xy)
    obj.angle = float(angle)
    obj.y_rot = math.degrees(obj.angle)


class SceneSampler:
    def __init__(self, sim, marker: MarkerSpec | None = None):
        self.sim = sim
        self.graph = LaneGraph(sim.drivable_tiles, sim.road_tile_size)
        segs = self.graph.segments
        self.places = {
            "lane": [s for s in segs if not s.in_intersection and s.turn == "STRAIGHT"],
            "curve": [s for s in segs if not s.in_intersection and s.turn != "STRAIGHT"],
            "intersection": [s for s in segs if s.in_intersection],
        }
        self.places = {k: v for k, v in self.places.items() if v}
        if not self.places:
            raise simmod.SimSetupError(f"map {sim.map_name} has no lanes to stand in")
        self.approaches = [s for s in segs if not s.in_intersection
                           and any(n.in_intersection for n in self.graph.successors(s))]
        self.footprints = [c for _, c in sim.static_footprints()]
        self.map_objects = list(sim.objects)
        self.decoys = [o for o in self.map_objects if o.kind not in TARGET_KINDS]  # visibility: per episode
        self.marker = marker or MarkerSpec()
        self._leader = None
        self._bots: dict[tuple[str, int], PlainBot] = {}
        self._duckies: dict[int, object] = {}
        self.camera_forward = simmod.CAMERA_FORWARD_M

    @property
    def half_hfov(self) -> float:
        """Half the horizontal field of view now: domain randomisation redraws the camera's at each reset."""
        sim = self.sim
        return math.atan(sim.camera_width / sim.camera_height * math.tan(math.radians(sim.cam_fov_y) / 2))

    # --- object pools ---------------------------------------------------------------

    def leader(self) -> simmod.LeaderBot:
        if self._leader is None:
            self._leader = simmod.LeaderBot(self.sim, self.marker, LeaderConfig().color)
        return self._leader

    def plain_bot(self, colour: str, index: int) -> PlainBot:
        key = (colour, index)
        if key not in self._bots:
            self._bots[key] = PlainBot(self.sim, self.marker, colour)
        return self._bots[key]

    def duckie(self, index: int, scale: float):
        if index not in self._duckies:
            desc = {"kind": "duckie", "mesh": simmod.gd.get_mesh("duckie"), "pos": np.zeros(3), "angle": 0.0,
                    "scale": 1.0, "optional": False, "static": True}
            self._duckies[index] = simmod.gd.WorldObj(desc, False, simmod.gd.SAFETY_RAD_MULT)
        obj = self._duckies[index]
        obj.scale = float(scale)
        return obj

    # --- poses ----------------------------------------------------------------------

    def follower_pose(self, rng: np.random.Generator, where: str | None = None) -> tuple[np.ndarray, float]:
        names = list(self.places)
        if where not in self.places:
            p = np.array([PLACE_WEIGHTS[n] for n in names])
            where = names[int(rng.choice(len(names), p=p / p.sum()))]
        segs = self.places[where]
        seg = segs[int(rng.integers(len(segs)))]
        point, heading = seg.at(float(rng.uniform(0.0, seg.length)))
        offset = float(np.clip(rng.normal(0.0, OFFSET_SD_M), -OFFSET_MAX_M, OFFSET_MAX_M))
        wander = float(np.clip(rng.normal(0.0, WANDER_SD), -WANDER_MAX, WANDER_MAX))
        left = np.array([-math.sin(heading), math.cos(heading)])
        return point + offset * left, wrap_angle(heading + wander)

    def camera_xy(self, xy, heading) -> np.ndarray:
        return np.asarray(xy) + self.camera_forward * np.array([math.cos(heading), math.sin(heading)])

    # --- sampling -------------------------------------------------------------------

    def sample(self, rng: np.random.Generator, kind: str | None = None) -> Scene:
        if kind is None:
            names = list(SCENE_WEIGHTS)
            p = np.array([SCENE_WEIGHTS[n] for n in names])
            kind = names[int(rng.choice(len(names), p=p / p.sum()))]
        if kind == "negative":
            scene = self._negative(rng)
            if scene is not None:
                return scene
            kind = "empty"
        xy, heading = self.follower_pose(rng)
        scene = Scene(kind, xy, heading)
        if kind == "leader":
            self._place(rng, scene, Placed(self.leader(), "duckiebot", True, True))
        elif kind == "markerless":
            for i in range(1 if rng.random() < 0.7 else 2):
                self._place(rng, scene, Placed(self._random_bot(rng, i), "duckiebot"))
        elif kind == "duckie":
            for i in range(int(rng.choice([1, 2, 3], p=[0.6, 0.25, 0.15]))):
                self._place(rng, scene, Placed(self._random_duckie(rng, i), "duckie"))
        elif kind == "mixed":
            self._mixed(rng, scene)
        return scene

    def _random_bot(self, rng, index: int) -> PlainBot:
        return self.plain_bot(BOT_COLOURS[int(rng.integers(len(BOT_COLOURS)))], index)

    def _random_duckie(self, rng, index: int):
        return self.duckie(index, DUCKIE_SCALES[int(rng.integers(len(DUCKIE_SCALES)))])

    def _mixed(self, rng, scene: Scene) -> None:
        """Two to four objects of both classes; often the second straight behind the first."""
        n = int(rng.choice([2, 3, 4], p=[0.5, 0.3, 0.2]))
        classes = ["duckiebot", "duckie"] + ["duckiebot" if rng.random() < 0.5 else "duckie" for _ in range(n - 2)]
        rng.shuffle(classes)
        bots = ducks = 0
        first = None
        for k, cls in enumerate(classes):
            if cls == "duckiebot":
                # The leader at most once, in a third of the scenes: most bots carry no marker.
                if bots == 0 and rng.random() < 0.3:
                    item = Placed(self.leader(), "duckiebot", True, True)
                else:
                    item = Placed(self._random_bot(rng, bots), "duckiebot")
                bots += 1
            else:
                item = Placed(self._random_duckie(rng, ducks), "duckie")
                ducks += 1
            if k == 1 and first is not None and rng.random() < 0.6:
                d0, b0 = first
                self._place(rng, scene, item, distance=d0 + float(rng.uniform(0.18, 0.6)),
                            bearing=b0 + float(rng.uniform(-0.08, 0.08)))
            else:
                placed = self._place(rng, scene, item)
                if k == 0 and placed is not None:
                    first = placed

    def _place(self, rng, scene: Scene, item: Placed, distance: float | None = None,
               bearing: float | None = None, tries: int = 12):
        """Put ``item`` at (distance from the camera to its centre, bearing + left, relative yaw),
        clear of the other placed objects and of static map objects; returns (distance, bearing)."""
        cam = self.camera_xy(scene.xy, scene.heading)
        r = RADIUS[item.cls]
        near = 0.15 if item.cls == "duckiebot" else 0.08
        for _ in range(tries):
            d = distance if distance is not None else self._distance(rng, near)
            b = bearing if bearing is not None else float(rng.uniform(-1, 1)) * (self.half_hfov + HALF_FOV_MARGIN)
            if rng.random() < 0.75:
                yaw = float(np.clip(rng.normal(0.0, math.radians(35.0)), -math.pi / 2, math.pi / 2))
            else:
                yaw = float(rng.uniform(-math.pi, math.pi))
            centre = cam + d * np.array([math.cos(scene.heading + b), math.sin(scene.heading + b)])
            if any(np.linalg.norm(centre - p.obj_xy) < r + RADIUS[p.cls] for p in scene.placed):
                continue
            if any(distance_to_polygon(centre[None], c)[0] < r for c in self.footprints):
                continue
            set_pose(item.obj, centre, wrap_angle(scene.heading + yaw))
            item.obj_xy = centre
            scene.placed.append(item)
            return d, b
        return None

    @staticmethod
    def _distance(rng, near: float) -> float:
        """A centre distance with every distance bin about equally likely: a bin first, then a
        distance in it (uniform distances would fill the wide far bin and starve the near ones)."""
        edges = [near, *(e for e in bins.DISTANCE_EDGES_M if e > near), FAR_M]
        k = int(rng.integers(len(edges) - 1))
        return float(rng.uniform(edges[k], edges[k + 1]))

    def _negative(self, rng) -> Scene | None:
        """The camera turned toward a decoy: a stop line ahead, or a sign, building, cone..."""
        options = (["stop_line"] if self.approaches else []) + (["object"] if self.decoys else [])
        if not options:
            return None
        if options[int(rng.integers(len(options)))] == "stop_line":
            seg = self.approaches[int(rng.integers(len(self.approaches)))]
            s = max(seg.length - self.camera_forward - float(rng.uniform(0.1, 0.9)), 0.0)
            point, heading = seg.at(s)
            offset = float(np.clip(rng.normal(0.0, OFFSET_SD_M), -OFFSET_MAX_M, OFFSET_MAX_M))
            wander = float(np.clip(rng.normal(0.0, WANDER_SD), -WANDER_MAX, WANDER_MAX))
            xy = point + offset * np.array([-math.sin(heading), math.cos(heading)])
            return Scene("negative", xy, wrap_angle(heading + wander))
        shown = [o for o in self.decoys if o.visible]  # domain randomisation hides optional objects
        if not shown:
            return None
        decoy = shown[int(rng.integers(len(shown)))]
        target = np.array([decoy.pos[0], -decoy.pos[2]])
        for _ in range(40):
            xy, heading = self.follower_pose(rng)
            rel = target - self.camera_xy(xy, heading)
            d = float(np.linalg.norm(rel))
            bearing = wrap_angle(math.atan2(rel[1], rel[0]) - heading)
            if 0.25 < d < 1.6 and abs(bearing) < math.radians(60):
                # Face it: a follower turning toward it in an intersection or a curve looks this way.
                turn = float(np.clip(bearing, -math.radians(30), math.radians(30)))
                return Scene("negative", xy, wrap_angle(heading + turn + float(rng.normal(0.0, math.radians(4)))))
        return None

    # --- the sim --------------------------------------------------------------------

    def apply(self, scene: Scene) -> None:
        """Put the follower and the scene's objects into the simulator (render only: no dynamics)."""
        self.sim.cur_pos = sim_pos(scene.xy)
        self.sim.cur_angle = float(scene.heading)
        for item in scene.placed:
            self.sim.objects.append(item.obj)

    def clear(self, scene: Scene) -> None:
        for item in scene.placed:
            if item.obj in self.sim.objects:
                self.sim.objects.remove(item.obj)

    def targets(self, scene: Scene) -> list[Placed]:
        """Everything a detector should find: the scene's objects and the map's own duckies and duckiebots."""
        own = [Placed(o, o.kind) for o in self.map_objects if o.kind in TARGET_KINDS and o.visible]
        return scene.placed + own
