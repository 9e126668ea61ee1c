"""The planner core: inputs in, one Command and the PlannerState out, per lane frame.

Pure and deterministic: it imports no Zenoh and reads no clock. Time is the
frame stamp of the lane estimate it answers (sim time), so a replay of the
same messages gives the same commands. The node adds what only a wall clock
can see (lane frames stopping altogether) through ``inputs_stale``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Optional

from services.planner import state_machine as sm
from services.planner.control import GapController, LaneController, RateLimiter, clamp
from services.planner.manoeuvre import ActionQueue, ManoeuvreDetector
from services.planner.odometry import Actuator, Odometry, Pose
from services.planner.road import RoadGrid
from services.planner.trackers import Leader, Noise, Policy, TrackerPolicy
from services.planner.trail import LeaderTrail
from services.planner.turns import LEFT, RIGHT, STRAIGHT, PurePursuit, plan_through
from shared import schema
from shared.geometry import wrap_angle

ACTION_STATE = {LEFT: sm.TURNING_LEFT, RIGHT: sm.TURNING_RIGHT, STRAIGHT: sm.GOING_STRAIGHT}
AT_LINE_EVENT = sm.AT_STOP_LINE
RESUME_EVENT = sm.RESUME


@dataclass
class StopLine:
    """The next stop line, counted down by odometry once it is out of the camera's view."""

    remaining_m: float  # axle to the line at the sighting
    at_distance: float  # odometry distance at that sighting
    sightings: int


class Planner:
    def __init__(self, params: dict, policy: Optional[str] = None):
        self.p = params
        tp = params["trackers"]
        noise = {name: Noise(**values) for name, values in tp["noise"].items() if name != "default"}
        self.trackers = TrackerPolicy(
            Policy.parse(policy or tp["policy"]), stale_s=tp["stale_s"], hold_s=tp["hold_s"],
            fallback_s=tp["fallback_s"], noise=_NoiseTable(noise, Noise(**tp["noise"]["default"])),
            accel_sigma=tp["accel_sigma"], yaw_accel_sigma=tp["yaw_accel_sigma"], min_confidence=tp["min_confidence"],
        )
        lp = params["lane"]
        self.lane_ctl = LaneController(lp["kp"], lp["ki"], lp["kd"], lp["lookahead_m"], lp["omega_max"],
                                       lp["i_limit"], lp["d_tau_s"], lp["min_speed_mps"])
        gp = params["gap"]
        self.gap_ctl = GapController(gp["target_m"], gp["band_m"], gp["kp"], params["speed"]["max_mps"], gp["rate_gain"])
        sp = params["speed"]
        self.speed = RateLimiter(sp["accel_mps2"], sp["decel_mps2"])
        mp = params["manoeuvre"]
        self.queue = ActionQueue()
        self.detector = ManoeuvreDetector(
            self.queue, turn_rad=math.radians(mp["turn_deg"]), straight_rad=math.radians(mp["straight_deg"]),
            lost_turn_rad=math.radians(mp["lost_turn_deg"]), straight_m=mp["straight_m"], window=mp["window"],
            min_samples=mp["min_samples"], history_s=mp["history_s"], lost_s=mp["lost_s"],
            edge_bearing_rad=math.radians(mp["edge_bearing_deg"]),
            camera_forward_m=params["intersection"]["camera_forward_m"],
        )
        self.fsm = sm.StateMachine()
        rp = params["robot"]
        self.odom = Odometry(Actuator(rp["delay_s"], rp["tau_v_s"], rp["tau_w_s"]))
        tp = params["trail"]
        self.trail = LeaderTrail(params["intersection"]["camera_forward_m"], tp["spacing_m"], tp["max_age_s"])
        self.leader: Optional[Leader] = None
        self.stop_line: Optional[StopLine] = None
        self.path: Optional[PurePursuit] = None
        self.path_started: Optional[float] = None
        self.cooldown_until_m = -1.0
        self.intersections_done = 0
        self.turns_taken: list[str] = []
        self.defaults_used = 0  # stop lines reached with no evidence of the leader's manoeuvre at all
        self._now: Optional[float] = None
        self._last_cmd = (0.0, 0.0)
        self._lane_invalid_since: Optional[float] = None
        self._lane_stale = False
        self._too_close = False
        self._last_leader_seen: Optional[float] = None
        self._started_at: Optional[float] = None
        self.grid = RoadGrid()  # the roads' directions in the odometry frame, from good lane estimates
        self.fired: list[tuple[str, str, str]] = []  # the last step's (from, event, to), for logs and tests

    # --- inputs that arrive between frames ----------------------------------

    def observe_target(self, name: str, target: schema.Target) -> None:
        self.trackers.observe(name, target)

    def set_tracker_alive(self, name: str, alive: bool) -> None:
        self.trackers.set_alive(name, alive)

    def inputs_stale(self) -> tuple[schema.Command, schema.PlannerState]:
        """The node's wall-clock watchdog tripped (no lane frames): stop now."""
        self._lane_stale = True
        before = self.fsm.state
        fired = self.fsm.offer({sm.EV_INPUTS_STALE})
        self.fired = [(before, fired, self.fsm.state)] if fired else []
        self.speed.reset()
        self._last_cmd = (0.0, 0.0)
        seq = self._last_seq if hasattr(self, "_last_seq") else 0
        stamp = self._now or 0.0
        return (schema.Command(seq=seq, stamp=stamp, linear_mps=0.0, angular_radps=0.0, source="planner"),
                self.state_msg(seq, stamp))

    # --- the step -------------------------------------------------------------

    def step(self, lane: schema.LaneEstimate, targets: Iterable[tuple[str, schema.Target]] = (),
             now: Optional[float] = None) -> tuple[schema.Command, schema.PlannerState]:
        """Answer one lane frame. ``targets`` are (tracker name, Target) pairs received since the last step."""
        now = float(lane.stamp if now is None else now)
        for name, target in targets:
            self.trackers.observe(name, target)
        dt = 0.0 if self._now is None else clamp(now - self._now, 0.0, self.p["watchdog"]["max_dt_s"])
        if self._started_at is None:
            self._started_at = now
        self._now = now
        self._last_seq = lane.seq
        self._lane_stale = False

        # Where we are now: the command answering the previous frame has been applied for dt.
        pose = self.odom.advance(self._last_cmd[0], self._last_cmd[1], dt)

        self.leader = self.trackers.update(now)
        if self.leader is not None:
            self._last_leader_seen = now
            self.detector.observe_leader(now, pose, self.leader.distance_m, self.leader.bearing_rad, self.leader.yaw_rad)
            if self.leader.seen_at >= now:  # measured this frame, not the filter coasting
                self.trail.add(now, pose, self.leader.distance_m, self.leader.bearing_rad, self.leader.yaw_rad)
        if self.leader is None or now - self.leader.seen_at > self.p["trail"]["extend_after_s"]:
            tp, ip = self.p["trail"], self.p["intersection"]
            self.trail.extend_through_bend(now, {"LEFT": ip["tile_m"] / 2 + ip["lane_offset_m"],
                                                 "RIGHT": ip["tile_m"] / 2 - ip["lane_offset_m"]},
                                           math.radians(tp["bend_min_deg"]), tp["bend_run_out_m"])
        self.trail.prune(now, pose)
        self._observe_lane(lane, pose, now)
        self.detector.update(now)

        events = self._events(lane, now)
        self.fired = []
        for _ in range(4):  # a step may chain (STOPPED -> MOVING_IN_LANE -> FOLLOWING); bounded
            before = self.fsm.state
            fired = self.fsm.offer(events)
            if fired is None:
                break
            self.fired.append((before, fired, self.fsm.state))
            self._on_enter(before, fired, now, pose, lane)
            events = self._events(lane, now)

        v, omega = self._command(lane, dt, pose, now)
        self._last_cmd = (v, omega)
        cmd = schema.Command(seq=lane.seq, stamp=lane.stamp, linear_mps=v, angular_radps=omega, source="planner")
        return cmd, self.state_msg(lane.seq, lane.stamp)

    # --- perception bookkeeping -------------------------------------------------

    def _observe_lane(self, lane: schema.LaneEstimate, pose: Pose, now: float) -> None:
        self._observe_road(lane, pose)
        if lane.valid or self.fsm.state in sm.MANOEUVRES or self.path is not None or self._trail_guides(pose):
            # Inside an intersection the path needs no lane; the clock starts again on the exit road.
            self._lane_invalid_since = None
        elif self._lane_invalid_since is None:
            self._lane_invalid_since = now
        ip = self.p["intersection"]
        if (lane.stop_line_distance_m is None or self.fsm.state in sm.MANOEUVRES or self.path is not None
                or self.odom.distance < self.cooldown_until_m):
            return
        remaining = lane.stop_line_distance_m + ip["camera_forward_m"]
        sl = self.stop_line
        same = sl is not None and abs(self._remaining(sl) - remaining) < 0.15
        if sl is not None and not same and sl.sightings >= ip["min_sightings"] and self._remaining(sl) > -0.3:
            # A confirmed line is counted down by odometry; a red line elsewhere (a cross street's,
            # seen as we near ours) must not restart the count and make us miss ours.
            return
        self.stop_line = StopLine(remaining, self.odom.distance, sl.sightings + 1 if same else 1)
        if self.stop_line.sightings >= ip["min_sightings"]:
            heading = lane.heading_rad if lane.valid else 0.0
            offset = lane.lateral_offset_m if lane.valid else 0.0
            self.detector.observe_stop_line(pose, remaining, heading, offset,
                                            same_as_last=self.stop_line.sightings > ip["min_sightings"], t=now)

    def _observe_road(self, lane: schema.LaneEstimate, pose: Pose) -> None:
        rp = self.p["road"]
        good = (lane.valid and lane.status == "ok" and lane.confidence >= rp["min_confidence"]
                and abs(lane.heading_rad) < rp["max_heading_rad"] and abs(self._last_cmd[1]) < rp["max_turn_radps"]
                and (lane.stop_line_distance_m is None or lane.stop_line_distance_m > rp["min_stop_line_m"]))
        if not good or self.fsm.state not in sm.IN_LANE or self.path is not None:
            return  # in bends and intersections, and on weak estimates, the lane is not along the grid
        road_theta = pose.theta - lane.heading_rad
        self.grid.fold_in(road_theta, rp["weight"])
        road = self.grid.road(road_theta)
        d = lane.lateral_offset_m  # the lane centre is d to our right
        self.grid.centre = (pose.x + d * math.sin(road), pose.y - d * math.cos(road), self.odom.distance)

    def _trail_guides(self, pose: Pose) -> bool:
        """The leader's trail reaches far enough ahead to steer by."""
        return self.p["trail"]["enabled"] and self.trail.target(pose, self.p["trail"]["lookahead_m"]) is not None

    def _remaining(self, sl: StopLine) -> float:
        return sl.remaining_m - (self.odom.distance - sl.at_distance)

    def stop_line_remaining(self) -> Optional[float]:
        sl = self.stop_line
        if sl is not None and self._remaining(sl) < -0.3:
            self.stop_line = None  # long passed without being taken (a false sighting): forget it
            return None
        ip = self.p["intersection"]
        if (sl is not None and self._remaining(sl) > ip["visible_m"]
                and self.odom.distance - sl.at_distance > ip["unseen_m"]):
            # Still far enough ahead that the camera must see it, yet not seen again for a while:
            # it was something else (a red object), not paint. A real line comes back if it is one.
            self.stop_line = None
            return None
        if sl is None or sl.sightings < self.p["intersection"]["min_sightings"]:
            return None
        return self._remaining(sl)

    # --- events ---------------------------------------------------------------

    def _events(self, lane: schema.LaneEstimate, now: float) -> set[str]:
        ev: set[str] = set()
        wp, gp, lp = self.p["watchdog"], self.p["gap"], self.p["leader"]
        fresh = self.trackers.fresh_names(now)
        stop = False
        if self._lane_stale or not fresh:
            ev.add(sm.EV_INPUTS_STALE)
            stop = True
        if self._lane_invalid_since is not None and now - self._lane_invalid_since > wp["lane_lost_s"]:
            if self.fsm.state not in sm.MANOEUVRES and self.path is None:
                ev.add(sm.EV_LANE_LOST)
                stop = True
        if self.leader is not None and now - self.leader.seen_at <= gp["too_close_fresh_s"]:
            # Judged on a measurement, not on the filter coasting: through a turn the straight-line
            # distance shrinks, and half a second of that closing rate extrapolated reads as "too close".
            gap = self.leader.distance_m
            if gap < gp["too_close_m"]:
                self._too_close = True
            elif gap > gp["resume_m"]:
                self._too_close = False
        if self._too_close:
            ev.add(sm.EV_LEADER_TOO_CLOSE)
            stop = True
        unseen_for = now - (self._last_leader_seen if self._last_leader_seen is not None else self._started_at)
        if self.leader is None and unseen_for > lp["lost_s"]:
            if self.fsm.state in (sm.MOVING_IN_LANE, sm.FOLLOWING, sm.STOPPED):
                ev.add(sm.EV_LEADER_LOST)
                stop = True
        if self.leader is None and self._too_close and unseen_for > lp["lost_s"]:
            self._too_close = False  # cannot be too close to what is gone; "lost" takes over
        if not stop:
            if self.path is not None:
                ev.add(RESUME_EVENT[self.path.path.action])
            ev.add(sm.EV_ALL_CLEAR)
        rem = self.stop_line_remaining()
        ip = self.p["intersection"]
        if rem is not None and rem <= ip["approach_m"]:
            ev.add(sm.EV_STOP_LINE_NEAR)
        if self.fsm.state == sm.APPROACHING_INTERSECTION and rem is not None and rem <= ip["trigger_m"]:
            action = self.queue.peek() or self._guess_action(now)
            ev.add(AT_LINE_EVENT[action])
        if self.path is not None and (self.path.done or now - (self.path_started or now) > ip["max_path_time_s"]):
            ev.add(sm.EV_MANOEUVRE_DONE)
        if self.leader is not None:
            ev.add(sm.EV_LEADER_SEEN)
        elif unseen_for > lp["unseen_s"]:
            ev.add(sm.EV_LEADER_UNSEEN)
        return ev

    def _guess_action(self, now: float) -> str:
        """Nothing queued at the line: the detector decides from what it has, else the default."""
        before = len(self.detector.decisions)
        action = self.detector.force(now, self.p["intersection"]["default_action"])
        self.defaults_used += int(self.detector.last_was_default and len(self.detector.decisions) > before)
        return action  # force() queued it; the transition pops it

    # --- entering states --------------------------------------------------------

    def _on_enter(self, before: str, event: str, now: float, pose: Pose, lane: schema.LaneEstimate) -> None:
        state = self.fsm.state
        if event in (sm.EV_AT_STOP_LINE_LEFT, sm.EV_AT_STOP_LINE_RIGHT, sm.EV_AT_STOP_LINE_STRAIGHT):
            action = self.queue.pop() or self.p["intersection"]["default_action"]
            if ACTION_STATE[action] != state:  # the queue changed between event and transition: keep them in step
                action = {v: k for k, v in ACTION_STATE.items()}[state]
            self.detector.line_passed()
            self._start_path(action, pose, lane, now)
        elif event == sm.EV_MANOEUVRE_DONE:
            self.grid.centre = None  # a new street
            self.intersections_done += 1
            self.turns_taken.append(self.path.path.action if self.path else "?")
            self.cooldown_until_m = self.odom.distance + self.p["intersection"]["cooldown_m"]
            self.path = None
            self.stop_line = None
            self.lane_ctl.reset()
        elif state == sm.STOPPED:
            self.speed.reset()
        if state == sm.MOVING_IN_LANE and before == sm.STOPPED:
            self.lane_ctl.reset()

    def _start_path(self, action: str, pose: Pose, lane: schema.LaneEstimate, now: float) -> None:
        ip = self.p["intersection"]
        rem = self.stop_line_remaining() or 0.0
        # The road is the grid direction nearest our heading (we are within 45 degrees of it at a stop line,
        # where the lane estimate itself is weakest); the lane centre is where good estimates last put it.
        if self.p["road"]["use_grid"]:
            road, offset = self._grid_lane(pose)
        else:
            road = pose.theta - (lane.heading_rad if lane.valid else 0.0)
            offset = self.grid.offset_of(pose.x, pose.y, road, self.odom.distance, self.p["road"]["memory_m"])
        if offset is None:
            offset = lane.lateral_offset_m if lane.valid else 0.0
        ahead = max(0.0, rem) + ip["entry_offset_m"]
        # The intersection frame: on the right-lane centre at the tile edge, along the road.
        ex = pose.x + ahead * math.cos(road) + offset * math.sin(road)
        ey = pose.y + ahead * math.sin(road) - offset * math.cos(road)
        at_line = self.detector.leader_at_line() if ip["entry_from_leader"] else None
        if at_line is not None:
            # Where the leader crossed the line: on the lane centre, along the road, whatever our lane
            # estimate says this close to the line. Keep our own countdown for the distance to it.
            lx, ly, road = at_line
            ex = lx + ip["entry_offset_m"] * math.cos(road)
            ey = ly + ip["entry_offset_m"] * math.sin(road)
            ahead = max(0.0, (ex - pose.x) * math.cos(road) + (ey - pose.y) * math.sin(road))
        path = plan_through(action, Pose(ex, ey, road), lead_in_m=ahead + 0.05, tile_m=ip["tile_m"],
                            lane_offset_m=ip["lane_offset_m"], run_out_m=ip["run_out_m"])
        self.path = PurePursuit(path, ip["lookahead_m"][action], ip["finish_m"], run_out_m=ip["run_out_m"])
        self.path_started = now
        self.stop_line = None

    # --- the command ------------------------------------------------------------

    def _command(self, lane: schema.LaneEstimate, dt: float, pose: Pose, now: float) -> tuple[float, float]:
        state = self.fsm.state
        sp = self.p["speed"]
        if state == sm.STOPPED:
            self.speed.reset()
            return 0.0, 0.0
        own_v = self.odom.speed
        if self.leader is not None:
            v_target = self.gap_ctl.speed(self.leader.distance_m, self.leader.distance_rate_mps, own_v)
        else:
            v_target = sp["cruise_mps"]
        if state == sm.MOVING_IN_LANE:
            v_target = min(v_target, sp["cruise_mps"]) if self.leader is None else v_target
        if state == sm.APPROACHING_INTERSECTION:
            gp = self.p["gap"]
            if self.leader is not None and self.leader.distance_m >= gp["target_m"] - gp["band_m"]:
                # A leader turning in the intersection ahead brings its marker closer in a straight line,
                # which reads as a leader slowing down; unless the gap is short, keep rolling to the line.
                v_target = max(v_target, sp["approach_min_mps"])
            v_target = min(v_target, sp["approach_mps"])
        if state in sm.MANOEUVRES:
            v_target = min(v_target, sp["turn_mps"])
        v = self.speed.update(min(v_target, sp["max_mps"]), dt)
        if state in sm.MANOEUVRES and self.path is not None:
            kappa = self.path.curvature(pose)
            omega = clamp(v * kappa, -self.p["lane"]["omega_max"], self.p["lane"]["omega_max"])
            return v, omega
        virtual = self._approach_lane(pose) if state == sm.APPROACHING_INTERSECTION else None
        kappa = self._trail_curvature(pose) if self.p["trail"]["enabled"] and virtual is None else None
        if virtual is not None:
            # The last stretch to a stop line is straight road along the grid. The leader's trail turns
            # into the intersection there (following it would cut the corner before the line), and the
            # lane estimate weakens as the lines end: steer on the remembered lane centre instead.
            omega = self.lane_ctl.update(virtual[0], virtual[1], v, dt)
        elif kappa is not None:
            # The leader's trail is the lane where it counts (curves); the PID only keeps its state warm.
            omega = v * kappa
            self.lane_ctl.reset()
        elif lane.valid:
            omega = self.lane_ctl.update(lane.lateral_offset_m, lane.heading_rad, v, dt)
        else:
            # No estimate this frame: hold the last yaw rate briefly (a dashed line's gap), decaying.
            omega = self._last_cmd[1] * 0.8
        return v, clamp(omega, -schema.MAX_OMEGA_RADPS, schema.MAX_OMEGA_RADPS)

    def _approach_lane(self, pose: Pose) -> Optional[tuple[float, float]]:
        """(lateral offset, heading error) against the grid road and the last good lane centre, or None."""
        if not self.p["road"]["approach_on_grid"]:
            return None
        road, offset = self._grid_lane(pose)
        return None if offset is None else (offset, wrap_angle(pose.theta - road))

    def _grid_lane(self, pose: Pose) -> tuple[float, Optional[float]]:
        """The grid road nearest our heading, and our offset from the remembered lane centre (None: too old)."""
        road = self.grid.road(pose.theta)
        return road, self.grid.offset_of(pose.x, pose.y, road, self.odom.distance, self.p["road"]["memory_m"])

    def _trail_curvature(self, pose: Pose) -> Optional[float]:
        """Pure pursuit on the trail from where we will be once the commands in flight have acted."""
        ahead = self.odom.predict(self.p["robot"]["delay_s"])
        return self.trail.curvature(ahead, self.p["trail"]["lookahead_m"])

    # --- state out --------------------------------------------------------------

    @property
    def state(self) -> str:
        return self.fsm.state

    @property
    def reason(self) -> str:
        return self.fsm.reason

    def state_msg(self, seq: int, stamp: float) -> schema.PlannerState:
        return schema.PlannerState(
            seq=seq, stamp=stamp, state=self.fsm.state, reason=self.fsm.reason, queue=self.queue.items(),
            tracker=self.trackers.in_use, trackers_alive=self.trackers.alive_names(),
            gap_m=None if self.leader is None else self.leader.distance_m,
            target_gap_m=self.p["gap"]["target_m"], intersections_done=self.intersections_done,
        )


class _NoiseTable(dict):
    """Per-tracker noise with a default for names the parameters do not list."""

    def __init__(self, known: dict[str, Noise], default: Noise):
        super().__init__(known)
        self.default = default

    def get(self, name, fallback=None):
        return super().get(name, self.default)
