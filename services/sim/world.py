"""The sim core: one episode of follower + scripted leader in gym-duckietown.

No bus here. ``World`` places the robots, steps the physics with a unicycle
command, renders the follower's camera and computes the ground truth; the
node (services.sim.node) only moves these through Zenoh.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from services.sim import simulator as simmod
from services.sim.autopilot import Autopilot, AutopilotConfig
from services.sim.camera import CameraModel
from services.sim.kinematics import WheelModel
from services.sim.leader import LeaderConfig, ScriptedLeader
from services.sim.marker import MarkerSpec
from services.sim.route import LaneGraph, Obstacle, Path, RouteError, is_intersection, parse_route, plan
from services.sim.simulator import SimSetupError
from shared import schema
from shared.geometry import wrap_angle

log = logging.getLogger("duckiefollow.sim")

MARKER_FACING_MAX_DEG = 70.0  # beyond this obliquity a detector cannot read a 4x4 tag
MARKER_MARGIN_PX = 2.0


@dataclass(frozen=True)
class EpisodeConfig:
    map_name: str = "ETH_small_intersect"
    seed: int = 0
    route: str = "random:6"
    gap_m: float = 0.5  # follower camera to leader rear, along the lane
    start: str = "auto"  # auto | "i,j" (a straight tile) | "x,y,theta" (planar pose)
    free_length_m: float = 20.0  # path length when the route has no turns
    # Routes keep off lanes where a static object stands closer than this to the lane centre
    # (half the robot's 0.15 m width plus 5.5 cm for its tracking error in turns); 0 drives through.
    obstacle_clearance_m: float = 0.13


@dataclass(frozen=True)
class WorldConfig:
    width: int = 640
    height: int = 480
    frame_rate: float = 30.0
    domain_rand: bool = False
    leader: LeaderConfig = field(default_factory=LeaderConfig)
    marker: MarkerSpec = field(default_factory=MarkerSpec)
    autopilot: Optional[AutopilotConfig] = None  # None: the follower obeys Commands


@dataclass
class StepEvents:
    intersections: list[schema.IntersectionEvent] = field(default_factory=list)


class World:
    def __init__(self, config: WorldConfig, episode: EpisodeConfig):
        self.config = config
        self.wheels = WheelModel.nominal()
        self.sim = simmod.make_simulator(episode.map_name, width=config.width, height=config.height,
                                         frame_rate=config.frame_rate, seed=episode.seed,
                                         domain_rand=config.domain_rand)
        self._loaded_map = simmod.resolve_map(episode.map_name)
        self.leader_bot = simmod.LeaderBot(self.sim, config.marker, config.leader.color)
        self.reset(episode)

    # --- episode ------------------------------------------------------------------

    def reset(self, episode: EpisodeConfig) -> None:
        """Start an episode; raises SimSetupError/RouteError and then keeps the old one."""
        resolved = simmod.resolve_map(episode.map_name)
        if resolved != self._loaded_map:
            self.sim._load_map(resolved)
            self._loaded_map = resolved
        sim = self.sim
        if self.leader_bot in sim.objects:
            sim.objects.remove(self.leader_bot)
        sim.seed(episode.seed)
        sim.reset()
        graph = LaneGraph(sim.drivable_tiles, sim.road_tile_size)
        if episode.obstacle_clearance_m > 0:
            graph.block([Obstacle(name, corners) for name, corners in sim.static_footprints()],
                        episode.obstacle_clearance_m)
        streams = np.random.SeedSequence(episode.seed).spawn(4)
        start_rng, route_rng, leader_rng, auto_rng = (np.random.default_rng(s) for s in streams)
        start_seg, start_s = self._start(graph, episode.start, start_rng, episode.route)
        path = plan(graph, start_seg, episode.route, route_rng, min_length_m=episode.free_length_m)
        path = Path(path.segments, path.turns, start=start_s)
        cam_fwd = simmod.CAMERA_FORWARD_M
        leader_s = episode.gap_m + cam_fwd + self.config.leader.rear_m
        if leader_s >= path.length - self.config.leader.front_m:
            raise RouteError(f"gap {episode.gap_m} m leaves no route for the leader")
        # commit
        self.episode, self.graph, self.path = episode, graph, path
        self.camera = CameraModel(self.config.width, self.config.height, float(sim.cam_fov_y),
                                  float(sim.cam_height), float(sim.cam_angle[0]), cam_fwd)
        self.leader = ScriptedLeader(path, leader_s, self.config.leader, leader_rng)
        self.autopilot = Autopilot(path, self.config.autopilot, auto_rng) if self.config.autopilot else None
        start = path.at(0.0)
        sim.place_ego(_sim_pos(start.point), start.heading)
        sim.objects.append(self.leader_bot)
        self._place_leader()
        self.frames = 0
        self._events: list[schema.IntersectionEvent] = []
        self._follower_tile = tuple(sim.get_grid_coords(sim.cur_pos))
        self._follower_entry: Optional[tuple[tuple[int, int], float]] = None
        self.follower_intersections = 0
        if sim.ego_off_road():
            raise SimSetupError(f"start pose {self.follower_pose()} is off the road")

    def _start(self, graph: LaneGraph, start: str, rng: np.random.Generator, route: str = ""):
        candidates = [seg for seg in graph.segments if seg.kind == "straight" and graph.drivable(seg)]
        if not candidates:
            candidates = [seg for seg in graph.segments if not seg.in_intersection and graph.drivable(seg)]
        _, n_random = parse_route(route)
        if n_random:
            # A random route starts where some drive passes its N turns (a map with dead ends has lanes that
            # cannot); if no lane can, the route's planner says so in one line.
            viable = [seg for seg in candidates if graph.choices_ahead(seg, n_random) >= n_random]
            candidates = viable or candidates
        if not candidates:
            raise SimSetupError("this map has no lane outside intersections to start in that static objects "
                                f"leave clear ({len(graph.blocked)} lanes blocked; obstacle_clearance_m 0 "
                                "drives through them)")
        parts = [p for p in start.replace(" ", "").split(",") if p] if start and start != "auto" else []
        if not parts:
            seg = candidates[int(rng.integers(len(candidates)))]
            return seg, 0.25 * seg.length
        try:
            numbers = [float(p) for p in parts]
        except ValueError:
            raise SimSetupError(f"start {start!r}: write auto, i,j (a tile) or x,y,theta (a pose)") from None
        if len(numbers) == 2:
            tile = (int(numbers[0]), int(numbers[1]))
            on_tile = [seg for seg in graph.by_tile.get(tile, []) if not seg.in_intersection]
            if not on_tile:
                good = ", ".join(f"{s.tile[0]},{s.tile[1]}" for s in candidates[:8:2])
                raise SimSetupError(f"start tile {tile} is not a lane tile outside an intersection "
                                    f"(off the road or in an intersection); try e.g. {good}")
            on_tile.sort(key=lambda seg: not graph.drivable(seg))  # a clear lane first, if the tile has one
            return on_tile[0], 0.25 * on_tile[0].length
        if len(numbers) == 3:
            xy, theta = np.array(numbers[:2]), numbers[2]
            found = graph.lane_pose(xy, theta)
            if found is None or abs(found[2]) > 0.2 or found[0].in_intersection:
                raise SimSetupError(
                    f"start pose x={xy[0]:.2f} y={xy[1]:.2f} theta={theta:.2f} is off the road (no right lane "
                    f"within 0.2 m heading that way, outside intersections); map tiles are "
                    f"{graph.tile_size} m, planar y = -sim z")
            seg, s, _, _ = found
            return seg, s
        raise SimSetupError(f"start {start!r}: write auto, i,j (a tile) or x,y,theta (a pose)")

    def _place_leader(self) -> None:
        place = self.leader.place()
        self.leader_bot.set_pose(_sim_pos(place.point), place.heading)

    # --- stepping -------------------------------------------------------------------

    @property
    def dt(self) -> float:
        return self.sim.delta_time

    @property
    def done(self) -> bool:
        return self.leader.done

    def autopilot_command(self) -> tuple[float, float]:
        xy, heading = self._follower_xy()
        return self.autopilot.command(xy, heading, self.leader.s, self.dt, simmod.CAMERA_FORWARD_M,
                                      self.config.leader.rear_m)

    def step(self, linear_mps: float, angular_radps: float) -> None:
        """Advance one frame with the follower commanded (v, omega)."""
        left, right = self.wheels.wheels(linear_mps, angular_radps)
        self.sim.update_physics(np.array([left, right]))
        for ev in self.leader.step(self.dt):
            self._events.append(schema.IntersectionEvent(robot="leader", kind=ev.kind, tile=list(ev.tile),
                                                         turn=ev.turn))
        self._place_leader()
        self._follower_crossings()
        self.frames += 1

    def _follower_crossings(self) -> None:
        tile = tuple(self.sim.get_grid_coords(self.sim.cur_pos))
        if tile == self._follower_tile:
            return
        kind_before = self.graph.kinds.get(self._follower_tile, "")
        kind_after = self.graph.kinds.get(tile, "")
        if is_intersection(kind_before) and self._follower_entry is not None:
            entry_tile, entry_heading = self._follower_entry
            change = wrap_angle(self.sim.cur_angle - entry_heading)
            turn = "LEFT" if change > math.pi / 4 else "RIGHT" if change < -math.pi / 4 else "STRAIGHT"
            self._events.append(schema.IntersectionEvent(robot="follower", kind="leave", tile=list(entry_tile),
                                                         turn=turn))
            self.follower_intersections += 1
            self._follower_entry = None
        if is_intersection(kind_after):
            self._follower_entry = (tile, self.sim.cur_angle)
            self._events.append(schema.IntersectionEvent(robot="follower", kind="enter", tile=list(tile)))
        self._follower_tile = tile

    def render(self) -> np.ndarray:
        """The follower's camera, RGB (H, W, 3) uint8."""
        return self.sim.render_obs()

    # --- ground truth ---------------------------------------------------------------

    def _follower_xy(self) -> tuple[np.ndarray, float]:
        p = self.sim.cur_pos
        return np.array([p[0], -p[2]]), wrap_angle(float(self.sim.cur_angle))

    def follower_pose(self) -> schema.Pose2D:
        xy, theta = self._follower_xy()
        return schema.Pose2D(x=float(xy[0]), y=float(xy[1]), theta=theta)

    def leader_pose(self) -> schema.Pose2D:
        p = self.leader_bot.pos
        return schema.Pose2D(x=float(p[0]), y=float(-p[2]), theta=wrap_angle(self.leader_bot.angle))

    def camera_info(self, seq: int = 0, stamp: float = 0.0, lockstep: bool = False) -> schema.CameraInfo:
        cam = self.camera
        return schema.CameraInfo(seq=seq, stamp=stamp, width=cam.width, height=cam.height,
                                 K=[float(k) for k in cam.K.ravel()], D=[], camera_height_m=cam.height_m,
                                 camera_pitch_rad=math.radians(cam.pitch_deg), camera_forward_m=cam.forward_m,
                                 lockstep=lockstep)

    def truth(self, seq: int = 0) -> schema.GroundTruth:
        """Ground truth for the frame rendered now; takes the events since the last call."""
        sim, cam = self.sim, self.camera
        pos, angle = sim.cur_pos, float(sim.cur_angle)
        xy, heading = self._follower_xy()
        fwd, left = np.array([math.cos(heading), math.sin(heading)]), np.array([-math.sin(heading), math.cos(heading)])

        corners = self.config.marker.corners_world(self.leader_bot.pos, self.leader_bot.angle)
        centre3 = corners.mean(axis=0)
        cam3 = cam.centre(pos, angle)
        to_marker = centre3 - cam3
        d_planar = np.array([to_marker[0], -to_marker[2]])
        bearing = math.atan2(float(d_planar @ left), float(d_planar @ fwd))
        box = cam.box(self.leader_bot.bbox_world(), pos, angle)
        uv, depth = cam.project(corners, pos, angle)
        # The tag faces backwards from the leader; visible when it faces the camera enough.
        back = np.array([-math.cos(self.leader_bot.angle), 0.0, math.sin(self.leader_bot.angle)])
        facing = float(back @ (-to_marker) / max(np.linalg.norm(to_marker), 1e-9))
        inside = ((uv[:, 0] >= MARKER_MARGIN_PX) & (uv[:, 0] <= cam.width - 1 - MARKER_MARGIN_PX)
                  & (uv[:, 1] >= MARKER_MARGIN_PX) & (uv[:, 1] <= cam.height - 1 - MARKER_MARGIN_PX))
        marker_visible = bool((depth > 0.05).all() and inside.all()
                              and facing > math.cos(math.radians(MARKER_FACING_MAX_DEG)))

        lane = self.graph.lane_pose(xy, heading)
        offset = lane_heading = stop_line = None
        if lane is not None:
            seg, _, offset, lane_heading = lane
            stop_line = self._stop_line_distance(seg, cam3, fwd)
        tile = sim.get_grid_coords(pos)
        tile_kind = self.graph.kinds.get(tuple(tile), "")
        if not tile_kind:
            t = sim._get_tile(*tile)
            tile_kind = t["kind"] if t else ""
        events, self._events = self._events, []
        collision = sim.ego_collides()
        leader_seg = self.path.segments[self.path.index_at(self.leader.s)]
        return schema.GroundTruth(
            seq=seq, stamp=float(sim.timestamp),
            follower=self.follower_pose(), leader=self.leader_pose(),
            leader_distance_m=float(np.linalg.norm(to_marker)), leader_bearing_rad=bearing,
            leader_yaw_rad=wrap_angle(self.leader_bot.angle - heading),
            leader_visible=box is not None,
            leader_box=schema.Box(x0=box[0], y0=box[1], x1=box[2], y1=box[3], label="duckiebot") if box else None,
            marker_visible=marker_visible,
            marker_corners=[[float(u), float(v)] for u, v in uv] if marker_visible else [],
            duckie_boxes=self._duckie_boxes(pos, angle),
            lane_offset_m=None if offset is None else float(offset),
            lane_heading_rad=None if lane_heading is None else float(lane_heading),
            stop_line_distance_m=stop_line,
            tile=[int(tile[0]), int(tile[1])], tile_kind=tile_kind,
            follower_in_intersection=is_intersection(tile_kind),
            leader_in_intersection=leader_seg.in_intersection,
            collision=collision, collision_with=sim.ego_collision_with() if collision else "",
            off_road=sim.ego_off_road(),
            follower_speed_mps=float(sim.speed), leader_speed_mps=float(self.leader.v),
            route_done=self.leader.done,
            events=events,
        )

    def _stop_line_distance(self, seg, cam3: np.ndarray, fwd: np.ndarray) -> Optional[float]:
        """Camera to the stop line at the entry of the next intersection, when
        the follower's lane runs straight into one (the approach tile)."""
        if seg.in_intersection:
            return None
        if not any(nxt.in_intersection for nxt in self.graph.successors(seg)):
            return None
        ahead = float((seg.end - np.array([cam3[0], -cam3[2]])) @ fwd)
        return ahead if ahead >= 0 else None

    def _duckie_boxes(self, pos, angle) -> list[schema.Box]:
        boxes = []
        for obj in self.sim.objects:
            if obj.kind != "duckie" or not obj.visible:
                continue
            lo, hi = obj.min_coords * obj.scale, obj.max_coords * obj.scale
            c, s = math.cos(obj.angle), math.sin(obj.angle)
            pts = np.array([[obj.pos[0] + c * x + s * z, y, obj.pos[2] - s * x + c * z]
                            for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            box = self.camera.box(pts, pos, angle)
            if box:
                boxes.append(schema.Box(x0=box[0], y0=box[1], x1=box[2], y1=box[3], label="duckie"))
        return boxes

    def map_layout(self) -> dict:
        """The loaded map as data (tools/eval/episode.py MapLayout): tile size, every tile's kind, static objects
        in planar metres, so an evaluation draws and indexes the map without the sim."""
        sim = self.sim
        tiles = []
        for j in range(sim.grid_height):
            for i in range(sim.grid_width):
                t = sim._get_tile(i, j)
                if t is not None:
                    tiles.append({"i": i, "j": j, "kind": str(t["kind"]), "drivable": bool(t["drivable"])})
        objects = [{"kind": str(obj.kind), "x": float(obj.pos[0]), "y": float(-obj.pos[2])}
                   for obj in sim.objects if obj is not self.leader_bot]
        return {"name": str(sim.map_name), "tile_size_m": float(sim.road_tile_size), "tiles": tiles, "objects": objects}

    def status(self) -> dict:
        return dict(map_name=self.sim.map_name, seed=self.episode.seed, route="".join(t[0] for t in self.path.turns),
                    leader_intersections=self.leader.intersections_done,
                    follower_intersections=self.follower_intersections, done=self.done)


def _sim_pos(xy: np.ndarray) -> np.ndarray:
    return np.array([xy[0], 0.0, -xy[1]])
