"""The planner core: inputs in, one Command and the PlannerState out, per lane frame.

Pure and deterministic: it imports no Zenoh and reads no clock. Time is the
frame stamp of the lane estimate it answers (sim time), so a replay of the
same messages gives the same commands. The node adds what only a wall clock
can see (lane frames stopping altogether) through ``inputs_stale``, and where
the camera sits on the robot (CameraInfo) through ``set_camera_forward``.

One step, in order: dead reckoning; the leader (tracker policy, trail,
manoeuvre detector); the lane and stop-line bookkeeping; then the state
machine, offered the events of a snapshot (``events.evaluate``, pure) until it
settles, with each transition's on-enter actions (``actions``); last the
command law (``command``). What the events need brought up to date first (the
too-close latch, the obstacle latch, forgetting a false stop line, deciding
the action at the line) is done in ``_events`` before each snapshot, in that
order. The detectors' sightings (obstacles) come in between frames, through
``observe_sightings``.
"""

from __future__ import annotations

import math
from typing import Iterable, Optional

from services.planner import events as ev
from services.planner import state_machine as sm
from services.planner.actions import Crossing, EnterActions
from services.planner.command import CommandLaw
from services.planner.control import clamp
from services.planner.lane_watch import LaneWatch
from services.planner.leader_watch import LeaderWatch
from services.planner.manoeuvre import ActionQueue, ManoeuvreDetector
from services.planner.obstacle_watch import ObstacleChecks
from services.planner.params import PlannerParams
from services.planner.stop_line import StopLineCountdown
from services.planner.trackers import Leader, Noise, Policy, TrackerPolicy
from services.planner.trail import LeaderTrail
from shared import schema
from shared.odometry import Actuator, Odometry, Pose

# Transitions one step may chain, bounded: STOPPED -> MOVING_IN_LANE -> APPROACHING_INTERSECTION ->
# WAITING_AT_STOP_LINE -> TURNING_* is the longest (all clear again, at the line, its action known).
MAX_CHAIN = 5
IN_LANE_BENDS = (sm.FOLLOWING, sm.MOVING_IN_LANE)  # where the gap is held along the trail in a bend
BEND_NO_LINE_S = 1.0  # ... once no stop line has been in view for this long: a lane's bend, not an intersection


class Planner:
    def __init__(self, params: PlannerParams, policy: Optional[str] = None,
                 camera_forward_m: Optional[float] = None):
        """``camera_forward_m``: the camera ahead of the axle (CameraInfo); until it is known, every step stops."""
        self.p = params
        self.trackers = _tracker_policy(params, policy)
        mp = params.manoeuvre
        self.queue = ActionQueue()
        self.detector = ManoeuvreDetector(
            self.queue, turn_rad=math.radians(mp.turn_deg), straight_rad=math.radians(mp.straight_deg),
            lost_turn_rad=math.radians(mp.lost_turn_deg), straight_m=mp.straight_m, window=mp.window,
            min_samples=mp.min_samples, history_s=mp.history_s, lost_s=mp.lost_s,
            edge_bearing_rad=math.radians(mp.edge_bearing_deg),
        )
        self.fsm = sm.StateMachine()
        rp = params.robot
        self.odom = Odometry(Actuator(rp.delay_s, rp.tau_v_s, rp.tau_w_s))
        # The camera's place is set below, or by the first CameraInfo; no fix is placed before (step stops).
        self.trail = LeaderTrail(0.0, params.trail.spacing_m, params.trail.max_age_s,
                                 bridge_m=params.trail.bridge_m)
        self.camera_forward_m: Optional[float] = None
        self.obstacles = ObstacleChecks(params.obstacles)
        if camera_forward_m is not None:
            self.set_camera_forward(camera_forward_m)
        self.stop_lines = StopLineCountdown(params.intersection)
        self.lanes = LaneWatch(params.road)
        self.grid = self.lanes.grid  # the roads' directions in the odometry frame, from good lane estimates
        self.leader_watch = LeaderWatch(params.gap, params.leader)
        self.law = CommandLaw(params, self.odom, self.lanes, self.trail)
        self.actions = EnterActions(params, self.queue, self.detector, self.stop_lines, self.lanes, self.odom,
                                    self.law)
        self.leader: Optional[Leader] = None
        self.defaults_used = 0  # stop lines reached with no evidence of the leader's manoeuvre at all
        self._now: Optional[float] = None
        self._last_seq = 0
        self._last_fix: Optional[tuple[float, float, float]] = None  # (frame time, gap, our odometer) last measured
        self._last_cmd = (0.0, 0.0)
        self._lane_stale = False
        self._red_line_seen_at: Optional[float] = None  # the last frame with a stop line in view
        self.fired: list[tuple[str, str, str]] = []  # the last step's (from, event, to), for logs and tests

    # --- inputs that arrive between frames ----------------------------------

    def observe_target(self, name: str, target: schema.Target) -> None:
        self.trackers.observe(name, target)

    def observe_sightings(self, name: str, sightings: schema.Sightings) -> None:
        """Everything tracker ``name`` saw in one frame (tracker.objects): the obstacle check reads it."""
        self.obstacles.observe(name, sightings)  # judged against the path of the last command

    def set_tracker_alive(self, name: str, alive: bool) -> None:
        self.trackers.set_alive(name, alive)

    def set_camera_forward(self, camera_forward_m: float) -> None:
        """Where the camera sits ahead of the axle: lane and tracker distances are from the camera."""
        self.camera_forward_m = camera_forward_m
        self.detector.camera_forward_m = camera_forward_m
        self.trail.camera_forward_m = camera_forward_m
        self.obstacles.camera_forward_m = camera_forward_m

    def inputs_stale(self) -> tuple[schema.Command, schema.PlannerState]:
        """The node's wall-clock watchdog tripped (no lane frames): stop now."""
        self._lane_stale = True
        self._offer_stop()
        stamp = self._now or 0.0
        return self._stop_command(self._last_seq, stamp), self.state_msg(self._last_seq, stamp)

    # --- the step -------------------------------------------------------------

    def step(self, lane: schema.LaneEstimate, targets: Iterable[tuple[str, schema.Target]] = (),
             now: Optional[float] = None) -> tuple[schema.Command, schema.PlannerState]:
        """Answer one lane frame. ``targets`` are (tracker name, Target) pairs received since the last step."""
        if self.camera_forward_m is None:
            # No stop line or leader fix can be placed without it (the lane service has no estimate
            # without CameraInfo either): stop, as for any missing input, and use nothing of this frame.
            self._offer_stop()
            return self._stop_command(lane.seq, lane.stamp), self.state_msg(lane.seq, lane.stamp)
        now = float(lane.stamp if now is None else now)
        for name, target in targets:
            self.trackers.observe(name, target)
        dt = 0.0 if self._now is None else clamp(now - self._now, 0.0, self.p.watchdog.max_dt_s)
        self.leader_watch.start(now, self.odom.distance)
        self._now = now
        self._last_seq = lane.seq
        self._lane_stale = False

        # Where we are now: the command answering the previous frame has been applied for dt.
        pose = self.odom.advance(self._last_cmd[0], self._last_cmd[1], dt)
        self._follow_leader(now, pose)
        self._observe_lane(lane, pose, now)
        self.detector.update(now)

        events = self._events(now)
        self.fired = []
        for _ in range(MAX_CHAIN):
            before = self.fsm.state
            fired = self.fsm.offer(events)
            if fired is None:
                break
            self.fired.append((before, fired, self.fsm.state))
            self.actions.enter(before, fired, self.fsm.state, now, pose, lane)
            events = self._events(now)

        v, omega = self.law.command(self.fsm.state, lane, dt, pose, self.leader, self.crossing.path, self._last_cmd[1],
                                    searching=self.leader_watch.searching(self.leader, now),
                                    gap_in_bend=self._gap_in_bend(now, pose),
                                    leader_crossing=self._leader_crossing(now),
                                    catching_up=self._catching_up(now, pose),
                                    standing_gap_m=self._standing_leader_gap(now, pose))
        self._last_cmd = (v, omega)
        self.obstacles.drive(v, omega)
        cmd = schema.Command(seq=lane.seq, stamp=lane.stamp, linear_mps=v, angular_radps=omega, source="planner")
        return cmd, self.state_msg(lane.seq, lane.stamp)

    def _offer_stop(self) -> None:
        before = self.fsm.state
        fired = self.fsm.offer({sm.EV_INPUTS_STALE})
        self.fired = [(before, fired, self.fsm.state)] if fired else []
        self.law.speed.reset()
        self._last_cmd = (0.0, 0.0)

    @staticmethod
    def _stop_command(seq: int, stamp: float) -> schema.Command:
        return schema.Command(seq=seq, stamp=stamp, linear_mps=0.0, angular_radps=0.0, source="planner")

    # --- bookkeeping ------------------------------------------------------------

    def _follow_leader(self, now: float, pose: Pose) -> None:
        """The filtered leader; its fixes feed the manoeuvre detector and the trail."""
        self.leader = self.trackers.update(now)
        if self.leader is not None:
            self.leader_watch.saw(now, self.odom.distance, self.leader.seen_at)
            self.detector.observe_leader(now, pose, self.leader.distance_m, self.leader.bearing_rad,
                                         self.leader.yaw_rad)
            if self.leader.seen_at >= now:  # measured this frame, not the filter coasting
                self.trail.add(now, pose, self.leader.distance_m, self.leader.bearing_rad, self.leader.yaw_rad)
                self._last_fix = (now, self.leader.distance_m, self.odom.distance)
        tp = self.p.trail
        if self.leader is None or now - self.leader.seen_at > tp.extend_after_s:
            ip = self.p.intersection
            radius = {"LEFT": ip.tile_m / 2 + ip.lane_offset_m, "RIGHT": ip.tile_m / 2 - ip.lane_offset_m}
            # Our heading is the road before the bend only while we drive straight (not in a bend ourselves).
            straight = self.p.driving.straight(self._last_cmd[1])
            self.trail.extend_through_bend(now, radius, math.radians(tp.bend_min_deg), tp.bend_run_out_m,
                                           own_heading=pose.theta if straight else None)
        self.trail.prune(now, pose)
        self.obstacles.follow_path(self.trail.points, pose)

    def _gap_in_bend(self, now: float, pose: Pose) -> Optional[tuple[float, float]]:
        """In a bend of the lane (the leader turned ``trail.bend_min_deg`` or more against us, and no stop
        line in view for ``BEND_NO_LINE_S``): (the gap along its trail, its speed over the ground from the
        trail). Between fixes (the marker turned away half-way round) the leader is taken on along the road
        at that speed from its last fix. Else None: the gap controller takes the straight line and the
        filter's closing rate, which on a straight are the same and answer a braking leader sooner. Not at
        an intersection: there the follower stops at its line whatever the gap, and hurrying to it after a
        leader turning beyond (regress_4way_adam seed 0, DOLO) it stood too close, the leader drove out of
        view and its RIGHT was never seen."""
        leader = self.leader
        if (not self.p.gap.along_trail_in_bends or leader is None or self.fsm.state not in IN_LANE_BENDS
                or abs(leader.yaw_rad) < math.radians(self.p.trail.bend_min_deg) or self._at_intersection(now)):
            return None
        along, speed = self.trail.gap_along(pose), self.trail.leader_speed(leader.seen_at)
        if along is None or speed is None:
            return None
        gap_m, fix_t = along
        return max(gap_m + speed * (now - fix_t), leader.distance_m), speed

    def _standing_leader_gap(self, now: float, pose: Pose) -> Optional[float]:
        """In the lane (not at an intersection), out of view for at most ``leader.standing_hold_s`` after it was
        last seen standing: the gap along its trail to that last fix, where it still is as far as we know.
        Else None. Not at an intersection: the follower stops at its line there anyway, and a leader there is
        crossing, not parked in our lane (moving off from its line and out of view within the trail's half
        second of speed, it read as standing and held the follower 1 s at its own line: regress_4way_adam
        seed 11)."""
        lp, measured_at = self.p.leader, self.leader_watch.measured_at
        if (self.leader is not None or measured_at is None or now - measured_at > lp.standing_hold_s
                or self.fsm.state not in IN_LANE_BENDS or self._at_intersection(now)):
            return None
        speed = self.trail.leader_speed(measured_at)
        along = self.trail.gap_along(pose)
        return along[0] if speed is not None and speed < lp.standing_mps and along is not None else None

    def _catching_up(self, now: float, pose: Pose) -> bool:
        """In a manoeuvre with the leader farther than the band: seen; or out of view round the turn for less
        than ``leader.lost_s``, taken on along its trail from its last fix at its speed there (as the gap in
        a bend is). With ``leader.reckon_out_of_view``, a leader last seen moving is taken on at cruise_mps at
        least, and where its trail does not reach ahead of us (we are turning off it) its gap is its last
        one less what we drove since."""
        if self.fsm.state not in sm.MANOEUVRES:
            return False
        far_m = self.p.gap.target_m + self.p.gap.band_m
        if self.leader is not None:
            return self.leader.distance_m > far_m
        if self.leader_watch.unseen_for(now) > self.p.leader.lost_s:
            return False
        reckon = self.p.leader.reckon_out_of_view
        along = self.trail.gap_along(pose)
        if along is not None:
            gap_m, fix_t = along
        elif reckon and self._last_fix is not None:
            fix_t, fix_gap_m, fix_odometer = self._last_fix
            gap_m = fix_gap_m - (self.odom.distance - fix_odometer)
        else:
            return False
        speed = self.trail.leader_speed(fix_t) or 0.0
        if reckon and speed >= self.p.leader.standing_mps:
            speed = max(speed, self.p.speed.cruise_mps)
        return gap_m + speed * (now - fix_t) > far_m

    def _leader_crossing(self, now: float) -> bool:
        """With ``gap.roll_behind_turning_leader`` (off by default): FOLLOWING at an intersection (a stop
        line in view within ``BEND_NO_LINE_S``, or one confirmed ahead) with the leader turned
        ``trail.bend_min_deg`` or more: it is turning through it."""
        leader = self.leader
        return (self.p.gap.roll_behind_turning_leader and leader is not None and self.fsm.state == sm.FOLLOWING
                and self._at_intersection(now) and abs(leader.yaw_rad) >= math.radians(self.p.trail.bend_min_deg))

    def _at_intersection(self, now: float) -> bool:
        """A stop line in view within ``BEND_NO_LINE_S``, or one confirmed ahead: not a lane's bend."""
        return ((self._red_line_seen_at is not None and now - self._red_line_seen_at < BEND_NO_LINE_S)
                or self.stop_line_remaining() is not None)

    def _observe_lane(self, lane: schema.LaneEstimate, pose: Pose, now: float) -> None:
        """The road grid, the lane-lost clock and the stop line's sightings, from this frame's lane estimate."""
        in_manoeuvre = self.fsm.state in sm.MANOEUVRES or self.crossing.path is not None
        self.lanes.fold_in(lane, pose, self.odom.distance, self.p.driving.straight(self._last_cmd[1]),
                           along_grid=self.fsm.state in sm.IN_LANE and self.crossing.path is None)
        self.lanes.note(lane.valid or in_manoeuvre or self._trail_guides(pose), now)
        if lane.stop_line_distance_m is not None:
            self._red_line_seen_at = now
        if lane.stop_line_distance_m is None or in_manoeuvre:
            return
        remaining = lane.stop_line_distance_m + self.camera_forward_m
        confirmed = self.stop_lines.sighted(remaining, self.odom.distance)
        if confirmed is not None:
            heading = lane.heading_rad if lane.valid else 0.0
            offset = lane.lateral_offset_m if lane.valid else 0.0
            self.detector.observe_stop_line(pose, remaining, heading, offset,
                                            same_as_last=confirmed.sightings > self.p.intersection.min_sightings,
                                            t=now)

    def _trail_guides(self, pose: Pose) -> bool:
        """The leader's trail reaches far enough ahead to steer by."""
        return self.p.trail.enabled and self.trail.target(pose, self.p.trail.lookahead_m) is not None

    def stop_line_remaining(self) -> Optional[float]:
        """Axle to the confirmed stop line (None: none), forgetting one that has turned out false."""
        return self.stop_lines.remaining(self.odom.distance)

    # --- events ---------------------------------------------------------------

    def _events(self, now: float) -> set[str]:
        """Bring what the events read up to date, then evaluate them from a snapshot."""
        self.leader_watch.judge_gap(self.leader, now)
        too_close = self.leader_watch.too_close
        self.leader_watch.forget_if_lost(self.leader, now)  # takes effect from the next snapshot on
        lane_invalid_for = self.lanes.invalid_for(now)
        self.leader_watch.judge_search(self.leader, now, self.odom.distance, lane_invalid_for,
                                       self.p.watchdog.lane_lost_s)
        self.obstacles.judge(now)
        remaining = self.stop_line_remaining()
        line_action = self._line_action(now) if self.fsm.state == sm.WAITING_AT_STOP_LINE else None
        path, started = self.crossing.path, self.crossing.started_at
        snapshot = ev.Snapshot(
            state=self.fsm.state, lane_stale=self._lane_stale, tracker_fresh=bool(self.trackers.fresh_names(now)),
            lane_invalid_for_s=lane_invalid_for, leader_seen=self.leader is not None,
            leader_unseen_for_s=self.leader_watch.unseen_for(now),
            leader_search_over=self.leader_watch.search_over, too_close=too_close,
            path_action=None if path is None else path.path.action, path_finished=path is not None and path.done,
            path_elapsed_s=now - (started or now), stop_line_m=remaining, line_action=line_action,
            obstacle_ahead=self.obstacles.blocked,
        )
        return ev.evaluate(snapshot, self.p)

    def _line_action(self, now: float) -> Optional[str]:
        """Standing at the line: the action to go with now, or None to wait on (the rules' pause, at rest;
        nothing queued yet and the wait not over). After the wait the detector decides from what it has."""
        ip, crossing = self.p.intersection, self.crossing
        waited = now - (crossing.waiting_since if crossing.waiting_since is not None else now)
        if crossing.at_rest_since is None and self.odom.speed < ip.rest_mps:
            crossing.at_rest_since = now
        rested = 0.0 if crossing.at_rest_since is None else now - crossing.at_rest_since
        action = self.queue.peek()
        if action is None and waited >= ip.wait_s:
            action = self._decide_at_line(now)
        return action if action is not None and (ip.pause_s <= 0 or rested >= ip.pause_s) else None

    def _decide_at_line(self, now: float) -> str:
        """Nothing queued at the line: the detector decides from what it has, else the default (and queues it)."""
        before = len(self.detector.decisions)
        action = self.detector.force(now, self.p.intersection.default_action)
        self.defaults_used += int(self.detector.last_was_default and len(self.detector.decisions) > before)
        return action  # force() queued it; the transition pops it

    # --- state out --------------------------------------------------------------

    @property
    def crossing(self) -> Crossing:
        """The intersection being crossed (its path, None outside one) and the turns taken so far."""
        return self.actions.crossing

    def state_msg(self, seq: int, stamp: float) -> schema.PlannerState:
        return schema.PlannerState(
            seq=seq, stamp=stamp, state=self.fsm.state, reason=self.fsm.reason, queue=self.queue.items(),
            tracker=self.trackers.in_use, trackers_alive=self.trackers.alive_names(),
            gap_m=None if self.leader is None else self.leader.distance_m,
            target_gap_m=self.p.gap.target_m, intersections_done=self.crossing.done, guesses=self.defaults_used,
        )


def _tracker_policy(params: PlannerParams, policy: Optional[str]) -> TrackerPolicy:
    tp = params.trackers
    noise = {name: Noise(n.distance_m, n.bearing_rad, n.yaw_rad) for name, n in tp.noise.items()}
    default = noise.pop("default")
    return TrackerPolicy(
        Policy.parse(policy or tp.policy), stale_s=tp.stale_s, hold_s=tp.hold_s, fallback_s=tp.fallback_s,
        noise=_NoiseTable(noise, default), accel_sigma=tp.accel_sigma, yaw_accel_sigma=tp.yaw_accel_sigma,
        min_confidence=tp.min_confidence,
    )


class _NoiseTable(dict):
    """Per-tracker noise with a default for names the parameters do not list."""

    def __init__(self, known: dict[str, Noise], default: Noise):
        super().__init__(known)
        self.default = default

    def get(self, name, fallback=None):
        return super().get(name, self.default)
