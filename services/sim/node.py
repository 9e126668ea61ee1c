"""The sim service on the bus: frames, camera info and ground truth out,
Commands in, episode control as a queryable.

A short loop around services.sim.world.World; everything it knows about the
simulator lives there. Its parameters come typed from services.sim.params,
and resets asked on the bus wait in services.sim.control for this loop, which
owns the GL context.
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import replace
from pathlib import Path
from typing import Optional

import cv2  # the sim environment's OpenCV 4.11
import msgspec

from services.sim.control import Control, ResetJob
from services.sim.montage import Montage, caption
from services.sim.params import SimParams, add_param_flags, load
from shared import keys, schema
from shared.bus import Node, add_bus_args, setup_logging
from shared.params import ParamError, add_param_args

log = logging.getLogger("duckiefollow.sim")

STOP = (0.0, 0.0)
# CameraInfo goes out with every frame for this long (wall) after a node joins the bus, so that a service
# started (or restarted) mid-episode has the camera model at once, not after up to info_every_frames frames.
JOIN_INFO_S = 1.0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m services.sim", description=__doc__.splitlines()[0])
    add_param_flags(p)
    p.add_argument("--summary", metavar="FILE", help="write the episode summary here as JSON on exit")
    p.add_argument("--montage", metavar="PNG", help="on exit, write top-down + camera views of the start and of "
                                                    "each intersection the follower left")
    p.add_argument("-v", "--verbose", action="store_true")
    add_param_args(p)
    add_bus_args(p)
    return p


# --- the loop ---------------------------------------------------------------------------


class SimService:
    def __init__(self, node: Node, world, params: SimParams):
        self.node, self.world, self.params = node, world, params
        self.clock = params.clock
        self.encoding = params.camera.encoding
        self.seq = 0
        # Lockstep waits for each frame's Command: a frame dropped on a congested link (a 900 kB image on a
        # loaded machine) would cost a timeout and a STOP step, and two runs of one seed would differ.
        self.images = node.publisher(keys.CAMERA_IMAGE, lossless=self.clock == "lockstep")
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
        self.montage: Optional[Montage] = None  # when --montage is given
        # A late joiner's liveliness token (it declares it before its subscriptions, which follow within
        # milliseconds): CameraInfo with every frame for JOIN_INFO_S. Written by Zenoh's thread, read by the loop.
        self._joined_at = -JOIN_INFO_S
        node.watch_alive(keys.alive_key("**", node.robot), self._on_alive)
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
        self.summary = EpisodeSummary(map_name=self._snapshot.map_name, seed=self._snapshot.seed,
                                      route=self._snapshot.route)
        self._done_at: Optional[float] = None
        self.infos.put(self.world.camera_info(self.seq, float(self.world.sim.timestamp), self.clock == "lockstep"))
        self._event("reset", f"start {self.world.follower_pose()}, leader gap {self.world.episode.gap_m} m")
        log.info("episode: map %s, seed %d, route %s, %s clock", self._snapshot.map_name, self._snapshot.seed,
                 self._snapshot.route or "(none)", self.clock)

    def _do_reset(self, job: ResetJob) -> None:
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
            job.reply = msgspec.structs.replace(self._make_status(), ok=False, error=str(err))
        else:
            self._new_episode()
            job.reply = self._snapshot
        job.done.set()

    def _on_alive(self, key: str, up: bool) -> None:
        if up:
            self._joined_at = time.monotonic()

    # frames

    def publish_frame(self) -> schema.GroundTruth:
        world, seq = self.world, self.seq
        rgb = world.render()
        truth = world.truth(seq)
        stamp = truth.stamp
        bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)  # ~10x faster than a numpy channel flip
        if self.encoding == "jpeg":
            ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.params.camera.jpeg_quality])
            data = buf.tobytes()
        else:
            data = bgr.tobytes()
        self.truths.put(truth)
        self.images.put(schema.Image(seq=seq, stamp=stamp, width=rgb.shape[1], height=rgb.shape[0],
                                     encoding=self.encoding, data=data))
        every = self.params.camera.info_every_frames
        joined = time.monotonic() - self._joined_at < JOIN_INFO_S
        if (every > 0 and seq % every == 0 and seq > 0) or joined:
            self.infos.put(world.camera_info(seq, stamp, self.clock == "lockstep"))
        self._episode_events(truth)
        events = self.summary.add(truth)
        for event in events:
            log.info("%s", event.text())
        if self.montage is not None and (events or seq == 0):
            # one column a frame: the start, else the frame's last event
            self.montage.add(world, rgb, caption(None if seq == 0 else events[-1], truth))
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
        timeout = self.params.lockstep_timeout_s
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
        if time.time() - at > self.params.stale_command_s:
            return STOP
        return cmd

    def _await_subscribers(self, timeout_s: float) -> None:
        """Lockstep: hold the first frame until something subscribes to the camera and to the truth (at most
        ``timeout_s``). A session that has just opened may not know the router's subscribers yet; a first
        frame put then reaches no one, its Command never comes, and the step it times out to (STOP) makes two
        runs of the same seed differ (tests/test_sim_service.py saw it as a flaky failure; waiting on the
        camera alone, the truth's first frame was still lost). With no truth subscriber at all (no recorder)
        the start waits ``timeout_s``."""
        publishers = (self.images, self.truths)
        deadline = time.monotonic() + timeout_s
        while not all(p.has_subscribers() for p in publishers) and time.monotonic() < deadline and self.node.ok():
            self.node.sleep(0.02)
        missing = [p.key for p in publishers if not p.has_subscribers()]
        if missing:
            log.info("no subscriber on %s after %.1f s: starting anyway", ", ".join(missing), timeout_s)

    # main loop

    def run(self) -> int:
        max_frames = self.params.max_frames
        exit_on_done = self.params.exit_on_done
        autopilot = self.world.autopilot is not None
        period = 1.0 / self.params.camera.frame_rate
        if self.clock == "lockstep":
            self._await_subscribers(self.params.lockstep_timeout_s)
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
                grace = self.params.done_grace_s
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
            Path(self.summary_path).write_text(json.dumps(dict(self.summary.as_dict(), counts=self.counts,
                                                               map=self.world.map_layout()), indent=1))
        return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging("sim", args.verbose)
    try:
        params = load(args)
        from services.sim.world import World

        world = World(params.world_config(), params.episode_config())
    except (ParamError, ValueError, RuntimeError) as err:  # RouteError is a ValueError, SimSetupError a RuntimeError
        log.error("%s", err)
        return 2
    with Node("sim", args) as node:
        service = SimService(node, world, params)
        service.summary_path = args.summary
        if args.montage:
            service.montage = Montage(args.montage)
        return service.run()
