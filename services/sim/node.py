"""The sim service on the bus: frames, camera info and ground truth out,
Commands in, episode control as a queryable.

A short loop around services.sim.world.World; everything it knows about the
simulator lives there. The GL context belongs to the main thread, so the
control queryable only queues a reset and waits for the loop to do it.
"""

from __future__ import annotations

import argparse
import logging
import queue
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Optional

import cv2  # the sim environment's OpenCV 4.11

from shared import keys, schema
from shared.bus import Node, add_bus_args, setup_logging
from shared.params import ParamError, add_param_args, load_params

log = logging.getLogger("duckiefollow.sim")

DEFAULTS = Path(__file__).with_name("defaults.yaml")
STOP = (0.0, 0.0)


# --- configuration ---------------------------------------------------------------

# flag -> parameter it sets (None values are left to the YAML)
FLAG_PARAMS = {
    "map": "map", "seed": "seed", "route": "route", "gap": "gap_m", "start": "start", "clock": "clock",
    "rate": "camera.frame_rate", "width": "camera.width", "height": "camera.height",
    "encoding": "camera.encoding", "max_frames": "max_frames", "lockstep_timeout": "lockstep_timeout_s",
    "leader_speed": "leader.speed_mps", "marker_id": "marker.id", "marker_size": "marker.size_m",
    "autopilot_noise": "autopilot.noise",
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m services.sim", description=__doc__.splitlines()[0])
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
    p.add_argument("--summary", metavar="FILE", help="write the episode summary here as JSON on exit")
    p.add_argument("--montage", metavar="PNG", help="on exit, write top-down + camera views of the start and of "
                                                    "each intersection the follower left")
    p.add_argument("--lockstep-timeout", type=float, help="longest wait for the Command answering a frame (s)")
    p.add_argument("--leader-speed", type=float, help="leader cruise speed (m/s)")
    p.add_argument("--marker-id", type=int)
    p.add_argument("--marker-size", type=float, help="marker black square side (m)")
    p.add_argument("--autopilot", action="store_true", default=None,
                   help="the follower drives the route itself from ground truth and ignores Commands")
    p.add_argument("--autopilot-noise", type=float, help="wander scale: 0 none, 1 ~4 cm / 0.1 rad/s")
    p.add_argument("-v", "--verbose", action="store_true")
    add_param_args(p)
    add_bus_args(p)
    return p


def load_config(args: argparse.Namespace) -> dict:
    sets = list(args.set)
    for flag, param in FLAG_PARAMS.items():
        value = getattr(args, flag)
        if value is not None:
            sets.append(f"{param}={value!r}" if isinstance(value, str) else f"{param}={value}")
    if args.exit_on_done is not None:
        sets.append(f"exit_on_done={'true' if args.exit_on_done else 'false'}")
    if args.autopilot:
        sets.append("autopilot.enabled=true")
    return load_params(DEFAULTS, args.params, sets)


def world_configs(params: dict):
    from services.sim.autopilot import AutopilotConfig
    from services.sim.leader import LeaderConfig
    from services.sim.marker import MarkerSpec
    from services.sim.world import EpisodeConfig, WorldConfig

    cam, lead, mark, auto = params["camera"], params["leader"], params["marker"], params["autopilot"]
    leader = LeaderConfig(speed_mps=float(lead["speed_mps"]), accel_mps2=float(lead["accel_mps2"]),
                          stop_line_pause_s=float(lead["stop_line_pause_s"]), stop_every_s=float(lead["stop_every_s"]),
                          stop_duration_s=float(lead["stop_duration_s"]),
                          speed_change_every_s=float(lead["speed_change_every_s"]),
                          speed_jitter=float(lead["speed_jitter"]))
    marker = MarkerSpec(marker_id=int(mark["id"]), size_m=float(mark["size_m"]),
                        centre_height_m=float(mark["centre_height_m"]))
    autopilot = None
    if auto["enabled"]:
        autopilot = AutopilotConfig(lookahead_m=float(auto["lookahead_m"]), max_speed_mps=float(auto["max_speed_mps"]),
                                    gap_m=float(auto["gap_m"]), noise=float(auto["noise"]))
    world = WorldConfig(width=int(cam["width"]), height=int(cam["height"]), frame_rate=float(cam["frame_rate"]),
                        domain_rand=bool(params["domain_rand"]), leader_color=str(lead["color"]),
                        leader=leader, marker=marker, autopilot=autopilot)
    episode = EpisodeConfig(map_name=str(params["map"]), seed=int(params["seed"]), route=str(params["route"] or ""),
                            gap_m=float(params["gap_m"]), start=str(params["start"]),
                            free_length_m=float(params["free_length_m"]),
                            obstacle_clearance_m=float(params["obstacle_clearance_m"]))
    return world, episode


# --- episode control -------------------------------------------------------------------


@dataclass
class _ResetJob:
    request: schema.EpisodeRequest
    done: threading.Event = field(default_factory=threading.Event)
    reply: Optional[schema.EpisodeStatus] = None


class Control:
    """The control queryable's side: answers status at once, queues resets
    for the main loop (which owns the GL context) and waits for them."""

    def __init__(self, status_fn):
        self._status_fn = status_fn
        self.jobs: "queue.Queue[_ResetJob]" = queue.Queue()

    def handle(self, request: schema.EpisodeRequest) -> schema.EpisodeStatus:
        if request.action == "status":
            return self._status_fn()
        job = _ResetJob(request)
        self.jobs.put(job)
        if not job.done.wait(60.0):
            return schema.EpisodeStatus(ok=False, error="reset not done within 60 s")
        return job.reply

    def pending(self) -> bool:
        return not self.jobs.empty()


# --- the loop ---------------------------------------------------------------------------


class SimService:
    def __init__(self, node: Node, world, episode, params: dict):
        self.node, self.world, self.params = node, world, params
        self.clock = params["clock"]
        self.encoding = params["camera"]["encoding"]
        self.seq = 0
        self.images = node.publisher(keys.CAMERA_IMAGE)
        self.infos = node.publisher(keys.CAMERA_INFO)
        self.truths = node.publisher(keys.SIM_TRUTH)
        self.episodes = node.publisher(keys.SIM_EPISODE)
        self.commands = node.subscribe(keys.PLANNER_CMD)
        self.control = Control(self.status)
        node.queryable(keys.SIM_CONTROL, schema.EpisodeRequest, self.control.handle,
                       lambda text: schema.EpisodeStatus(ok=False, error=text))
        self.counts = dict(commands=0, stale=0, timeouts=0, rejected=0)
        self._malformed_seen = 0
        self._latest: Optional[tuple[tuple[float, float], float]] = None  # realtime: (cmd, received_at)
        self._snapshot = self._make_status()
        self.summary_path: Optional[str] = None
        self.montage = None  # services.sim.montage.Montage when --montage is given
        self._new_episode()

    # status

    def _make_status(self) -> schema.EpisodeStatus:
        st = self.world.status()
        return schema.EpisodeStatus(ok=True, map_name=st["map_name"], seed=st["seed"], route=st["route"],
                                    clock=self.clock, seq=self.seq, stamp=float(self.world.sim.timestamp),
                                    leader_intersections=st["leader_intersections"],
                                    follower_intersections=st["follower_intersections"], done=st["done"])

    def status(self) -> schema.EpisodeStatus:
        return self._snapshot  # built by the main loop: never touch the simulator from a zenoh thread

    def _event(self, kind: str, detail: str = "") -> None:
        st = self._snapshot
        self.episodes.put(schema.EpisodeEvent(seq=self.seq, stamp=float(self.world.sim.timestamp), kind=kind,
                                              map_name=st.map_name, seed=st.seed, route=st.route, detail=detail))

    def _new_episode(self) -> None:
        from services.sim.summary import EpisodeSummary

        self._collided = self._off_road = self._done_announced = False
        self._snapshot = self._make_status()
        sp = self.params["summary"]
        self.summary = EpisodeSummary(gap_target_m=float(sp["gap_target_m"]), gap_band_m=float(sp["gap_band_m"]),
                                      map_name=self._snapshot.map_name, seed=self._snapshot.seed,
                                      route=self._snapshot.route)
        self._done_at: Optional[float] = None
        self.infos.put(self.world.camera_info(self.seq, float(self.world.sim.timestamp)))
        self._event("reset", f"start {self.world.follower_pose()}, leader gap {self.world.episode.gap_m} m")
        log.info("episode: map %s, seed %d, route %s, %s clock", self._snapshot.map_name, self._snapshot.seed,
                 self._snapshot.route or "(none)", self.clock)

    def _do_reset(self, job: _ResetJob) -> None:
        from services.sim.route import RouteError
        from services.sim.simulator import SimSetupError

        req, old = job.request, self.world.episode
        episode = replace(old, map_name=req.map_name or old.map_name,
                          seed=old.seed if req.seed is None else req.seed,
                          route=old.route if req.route is None else req.route,
                          gap_m=old.gap_m if req.gap_m is None else req.gap_m)
        try:
            self.world.reset(episode)
        except (SimSetupError, RouteError, ValueError) as err:
            log.warning("reset refused: %s", err)
            try:
                self.world.reset(old)
            except Exception:
                log.exception("could not restore the previous episode")
            job.reply = schema.EpisodeStatus(ok=False, error=str(err), **_status_fields(self._make_status()))
        else:
            self._new_episode()
            job.reply = self._snapshot
        job.done.set()

    # frames

    def publish_frame(self) -> schema.GroundTruth:
        world, seq = self.world, self.seq
        rgb = world.render()
        truth = world.truth(seq)
        stamp = truth.stamp
        bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)  # ~10x faster than a numpy channel flip
        if self.encoding == "jpeg":
            ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(self.params["camera"]["jpeg_quality"])])
            data = buf.tobytes()
        else:
            data = bgr.tobytes()
        self.truths.put(truth)
        self.images.put(schema.Image(seq=seq, stamp=stamp, width=rgb.shape[1], height=rgb.shape[0],
                                     encoding=self.encoding, data=data))
        every = int(self.params["camera"]["info_every_frames"])
        if every > 0 and seq % every == 0 and seq > 0:
            self.infos.put(world.camera_info(seq, stamp))
        self._episode_events(truth)
        lines = self.summary.add(truth)
        for line in lines:
            log.info("%s", line)
        if self.montage is not None and (lines or seq == 0):
            last = lines[-1] if lines else ""
            alarm = last.startswith(("COLLISION", "OFF ROAD"))
            what = ("start" if seq == 0 else last.split(":")[0] if alarm else
                    last.split(",")[0].replace("intersection ", "#").replace(" done: follower", ""))
            self.montage.add(world, rgb, f"{what}  t {truth.stamp:.0f} s  gap {truth.leader_distance_m:.2f} m")
        return truth

    def _episode_events(self, truth: schema.GroundTruth) -> None:
        for ev in truth.events:
            self._event("intersection", f"{ev.robot} {ev.kind} tile {ev.tile[0]},{ev.tile[1]} {ev.turn}".strip())
        if truth.collision and not self._collided:
            self._event("collision", f"follower at {truth.follower} touches {truth.collision_with or '?'}")
        if truth.off_road and not self._off_road:
            self._event("off_road", f"follower at {truth.follower}")
        self._collided, self._off_road = truth.collision, truth.off_road
        if truth.route_done and not self._done_announced:
            self._done_announced = True
            self._event("done", "the leader drove its whole route")

    # commands

    def _rejected_since(self) -> bool:
        """A Command failed to decode or validate since the last look (the bus counted and logged it)."""
        total = self.node.malformed_total()
        new = total > self._malformed_seen
        if new:
            self.counts["rejected"] += total - self._malformed_seen
            self._malformed_seen = total
        return new

    def _lockstep_command(self) -> Optional[tuple[float, float]]:
        """The Command answering frame seq; STOP on timeout or a rejected one;
        None when a reset request arrived meanwhile."""
        timeout = float(self.params["lockstep_timeout_s"])
        deadline = time.monotonic() + timeout
        while self.node.ok():
            if self.control.pending():
                return None
            remaining = deadline - time.monotonic()
            got = self.commands.recv(timeout=max(0.0, min(0.05, remaining)))
            if got is not None:
                cmd = got.msg
                if cmd.seq == self.seq:
                    self.counts["commands"] += 1
                    return cmd.linear_mps, cmd.angular_radps
                self.counts["stale"] += 1
                continue
            if self._rejected_since():
                log.warning("frame %d: rejected Command, stopping the robot for this frame", self.seq)
                return STOP
            if remaining <= 0:
                self.counts["timeouts"] += 1
                if self.counts["timeouts"] in (1, 10) or self.counts["timeouts"] % 100 == 0:
                    log.warning("no Command for frame %d within %.2f s: robot stopped for this frame "
                                "(%d timeouts so far)", self.seq, timeout, self.counts["timeouts"])
                return STOP
        return STOP

    def _realtime_command(self) -> tuple[float, float]:
        while (got := self.commands.take()) is not None:
            self.counts["commands"] += 1
            self._latest = ((got.msg.linear_mps, got.msg.angular_radps), got.received_at)
        if self._rejected_since():
            log.warning("rejected Command: robot stopped until a valid one arrives")
            self._latest = None
        if self._latest is None:
            return STOP
        cmd, at = self._latest
        if time.time() - at > float(self.params["stale_command_s"]):
            return STOP
        return cmd

    # main loop

    def run(self) -> int:
        max_frames = int(self.params["max_frames"])
        exit_on_done = bool(self.params["exit_on_done"])
        autopilot = self.world.autopilot is not None
        period = 1.0 / float(self.params["camera"]["frame_rate"])
        next_tick = time.monotonic()
        while self.node.ok():
            while self.control.pending():
                self._do_reset(self.control.jobs.get())
            truth = self.publish_frame()
            self._snapshot = self._make_status()
            if max_frames and self.seq + 1 >= max_frames:
                self._event("timeout", f"max frames {max_frames} reached")
                log.info("max frames %d reached, exiting", max_frames)
                break
            if exit_on_done and truth.route_done:
                # The leader is done; the follower, a gap behind, still has its last intersection to leave.
                self._done_at = truth.stamp if self._done_at is None else self._done_at
                grace = float(self.params["done_grace_s"])
                if self.summary.follower_caught_up or truth.stamp - self._done_at >= grace:
                    log.info("route driven in %d frames%s, exiting", self.seq + 1,
                             "" if self.summary.follower_caught_up else f" (follower not through after {grace:.0f} s)")
                    break
            if self.clock == "realtime":
                next_tick += period
                delay = next_tick - time.monotonic()
                if delay < -period:
                    next_tick = time.monotonic()  # fell behind: do not try to catch up in a burst
                elif delay > 0 and not self.node.sleep(delay):
                    break
            if autopilot:
                self._rejected_since()  # Commands are ignored, bad ones still counted
                self.commands.take()
                cmd = self.world.autopilot_command()
            elif self.clock == "lockstep":
                cmd = self._lockstep_command()
                if cmd is None:
                    continue  # a reset came first: its episode gets a fresh frame
            else:
                cmd = self._realtime_command()
            self.world.step(*cmd)
            self.seq += 1
        log.info("stopping after %d frames: %s", self.seq + 1, self.counts)
        log.info("%s", self.summary.text())
        if self.montage is not None and (path := self.montage.write()) is not None:
            log.info("montage: %s", path)
        if self.summary_path:
            import json

            Path(self.summary_path).parent.mkdir(parents=True, exist_ok=True)
            Path(self.summary_path).write_text(json.dumps(dict(self.summary.as_dict(), counts=self.counts), indent=1))
        return 0


def _status_fields(st: schema.EpisodeStatus) -> dict:
    return {k: getattr(st, k) for k in ("map_name", "seed", "route", "clock", "seq", "stamp",
                                        "leader_intersections", "follower_intersections", "done")}


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging("sim", args.verbose)
    try:
        params = load_config(args)
        if params["clock"] not in ("lockstep", "realtime"):
            raise ParamError(f"clock must be lockstep or realtime, got {params['clock']!r}")
        world_cfg, episode = world_configs(params)
        from services.sim.world import World

        world = World(world_cfg, episode)
    except (ParamError, ValueError, RuntimeError) as err:  # RouteError is a ValueError, SimSetupError a RuntimeError
        log.error("%s", err)
        return 2
    with Node("sim", args) as node:
        service = SimService(node, world, episode, params)
        service.summary_path = args.summary
        if args.montage:
            from services.sim.montage import Montage

            service.montage = Montage(args.montage)
        return service.run()
