"""The command law: forward speed and yaw rate for the state the machine is in.

Speed: the gap controller when the leader is in view, else cruise (the search
speed once a leader seen before is out of view); capped per state and by a
stopping envelope (never too fast to stop short of a leader in view that
stopped dead, or of one last seen standing), rate-limited (stops are immediate). Steering: pure pursuit on the
intersection path in a manoeuvre; on the remembered lane centre along the road
grid in the last stretch to a stop line; pure pursuit on the leader's trail
where it reaches ahead; else the lane PID.
"""

from __future__ import annotations

import math
from typing import Optional

from services.planner import state_machine as sm
from services.planner.control import GapController, LaneController, RateLimiter, clamp
from services.planner.lane_watch import LaneWatch
from services.planner.params import PlannerParams
from services.planner.trackers import Leader
from services.planner.trail import LeaderTrail
from services.planner.turns import PurePursuit
from shared import schema
from shared.geometry import wrap_angle
from shared.odometry import Odometry, Pose

HOLD_DECAY = 0.8  # per frame without a lane estimate, of the last yaw rate held (a dashed line's gap)


class CommandLaw:
    def __init__(self, p: PlannerParams, odom: Odometry, lanes: LaneWatch, trail: LeaderTrail):
        self.p, self.odom, self.lanes, self.trail = p, odom, lanes, trail
        self.lane_ctl = LaneController.from_params(p.lane)
        self.gap_ctl = GapController(p.gap.target_m, p.gap.band_m, p.gap.kp, p.speed.max_mps, p.gap.rate_gain)
        self.speed = RateLimiter(p.speed.accel_mps2, p.speed.decel_mps2)
        self.lane_guarding = False  # the lane PID steers instead of the trail (_lane_guard)
        self.approach_on_grid = False  # this approach steers along the grid (_approach_lane): we drove straight

    def command(self, state: str, lane: schema.LaneEstimate, dt: float, pose: Pose, leader: Optional[Leader],
                path: Optional[PurePursuit], last_omega: float, searching: bool = False,
                gap_in_bend: Optional[tuple[float, float]] = None,
                leader_crossing: bool = False, catching_up: bool = False,
                standing_gap_m: Optional[float] = None) -> tuple[float, float]:
        """``searching``: the leader, seen before, is out of view: in the lane no faster than ``leader.search_mps``
        (an approach and an intersection path keep their own caps: they end at a line or a tile's edge).
        ``gap_in_bend``: (the gap along the leader's trail, its speed over the ground) for the gap controller,
        instead of the straight line and our speed plus its rate (None: those). ``leader_crossing``: the
        leader is turning through the intersection ahead (FOLLOWING keeps rolling as APPROACHING does).
        ``catching_up``: in a manoeuvre, the leader is farther than the band (``speed.catch_up_mps``).
        ``standing_gap_m``: out of view, last seen standing: the gap along its trail to it (None: not so)."""
        if state in (sm.STOPPED, sm.WAITING_AT_STOP_LINE):
            self.speed.reset()
            return 0.0, 0.0
        action = path.path.action if path is not None else None
        v_target = self._target_speed(state, leader, gap_in_bend, leader_crossing,
                                      catch_up=action if catching_up else None, standing_gap_m=standing_gap_m)
        if searching and state == sm.MOVING_IN_LANE:
            v_target = min(v_target, self.p.leader.search_mps)
        v = self.speed.update(min(v_target, self.p.speed.max_mps), dt)
        if state in sm.MANOEUVRES and path is not None:
            omega_max = self.p.lane.omega_max
            at = self.odom.predict(self.p.robot.delay_s) if self.p.intersection.pursue_predicted else pose
            return v, clamp(v * path.curvature(at), -omega_max, omega_max)
        virtual = self._approach_lane(pose, lane, last_omega) if state == sm.APPROACHING_INTERSECTION else None
        if state != sm.APPROACHING_INTERSECTION:
            self.approach_on_grid = False
        guarded = self._lane_guard(lane, last_omega)
        kappa = self._trail_curvature() if self.p.trail.enabled and virtual is None and not guarded else None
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
            kappa_lane = self.lane_ctl.curvature_for(lane.curvature_per_m, lane.curvature_ahead_per_m,
                                                     lane.curvature_change_m, v)
            omega = self.lane_ctl.update(lane.lateral_offset_m, lane.heading_rad, v, dt, kappa_lane)
        else:
            # No estimate this frame: hold the last yaw rate briefly (a dashed line's gap), decaying.
            omega = last_omega * HOLD_DECAY
        return v, clamp(omega, -schema.MAX_OMEGA_RADPS, schema.MAX_OMEGA_RADPS)

    def _lane_guard(self, lane: schema.LaneEstimate, turning_radps: float) -> bool:
        """A good lane estimate (``trail.lane_guard_confidence``) says we are leaving the lane
        (``trail.lane_guard_m``): the lane PID steers, not the trail, until it is back within
        ``trail.lane_release_m``; once guarding, an estimate down to ``trail.lane_guard_hold_confidence`` keeps
        it (confidence flickers across one threshold from frame to frame, and the trail and the PID took turns
        at the wheel: udem1 seed 12). No estimate that good this frame: the trail (it finishes a bend the
        leader went round out of view; held on, the PID had nothing to steer by and the follower drove straight
        on out of a bend: robotarium2 seed 11). It takes over only while we turn no faster than
        ``driving.straight_max_radps`` (``turning_radps``: our last yaw rate): in a bend the trail steers;
        once guarding, its own correction may turn faster."""
        tp = self.p.trail
        least = tp.lane_guard_hold_confidence if self.lane_guarding else tp.lane_guard_confidence
        if self.lanes.confident(lane, least):
            off = abs(self.lane_ctl.error(lane.lateral_offset_m, lane.heading_rad))
            engage = off >= tp.lane_guard_m and self.p.driving.straight(turning_radps)
            self.lane_guarding = engage or (self.lane_guarding and off > tp.lane_release_m)
        else:
            self.lane_guarding = False
        return self.lane_guarding

    def stopping_speed(self, gap_m: float, standstill_m: float) -> float:
        """The fastest we may drive at ``gap_m`` and, were the leader to stop dead now, still come to rest no
        nearer than ``standstill_m``: after a command to stop we roll on for about ``gap.stop_time_s``."""
        return max(0.0, (gap_m - standstill_m) / self.p.gap.stop_time_s)

    def _target_speed(self, state: str, leader: Optional[Leader], gap_in_bend: Optional[tuple[float, float]],
                      leader_crossing: bool = False, catch_up: Optional[str] = None,
                      standing_gap_m: Optional[float] = None) -> float:
        """``catch_up``: the manoeuvre under way while the leader is farther than the band, else None.
        ``standing_gap_m``: as ``command`` has it."""
        sp = self.p.speed
        if leader is None and catch_up is not None:
            v_target = sp.catch_up_mps.of(catch_up)  # out of view round the turn, and at least this far ahead
        elif leader is not None and gap_in_bend is not None:
            gap_m, leader_speed = gap_in_bend
            v_target = self.gap_ctl.speed(gap_m, leader_speed - self.odom.speed, self.odom.speed)
        elif leader is not None:
            v_target = self.gap_ctl.speed(leader.distance_m, leader.distance_rate_mps, self.odom.speed)
        else:
            v_target = sp.cruise_mps
        if state == sm.MOVING_IN_LANE:
            v_target = min(v_target, sp.cruise_mps) if leader is None else v_target
        gp = self.p.gap
        turned = leader is not None and abs(leader.yaw_rad) >= math.radians(self.p.trail.bend_min_deg)
        rolling = (state == sm.APPROACHING_INTERSECTION and turned) or (state == sm.FOLLOWING and leader_crossing)
        rolling = rolling and leader.distance_m >= gp.target_m - gp.band_m
        if rolling:
            # A leader turning in the intersection ahead brings its marker closer in a straight line,
            # which reads as a leader slowing down; unless the gap is short, keep rolling to the line. Not
            # behind a leader straight ahead: it closes in because it has stopped (at its own line).
            v_target = max(v_target, sp.approach_min_mps)
        if leader is not None:
            # Rolling, the leader is (mostly) crossing out of our way: only "too close" is kept from it then.
            gap_m = gap_in_bend[0] if gap_in_bend is not None else leader.distance_m
            v_target = min(v_target, self.stopping_speed(gap_m, gp.too_close_m if rolling else gp.standstill_m))
        elif standing_gap_m is not None:  # out of view, where it last stood
            v_target = min(v_target, self.stopping_speed(standing_gap_m, gp.standstill_m))
        if state == sm.APPROACHING_INTERSECTION:
            v_target = min(v_target, sp.approach_mps)
        if state in sm.MANOEUVRES:
            v_target = min(v_target, sp.turn_mps if catch_up is None else sp.catch_up_mps.of(catch_up))
        return v_target

    def _approach_lane(self, pose: Pose, lane: schema.LaneEstimate,
                       turning_radps: float) -> Optional[tuple[float, float]]:
        """(lateral offset, heading error) against the grid road and the last good lane centre, or None.

        Only from when we drive straight (``driving.straight_max_radps``; ``turning_radps``: our last yaw rate),
        and then for the rest of the approach, whatever its own corrections turn: a stop line ends a straight,
        and along the grid in a bend is across the road. On loop_obstacles (no intersection at all) a red
        blob in a right curve, seen 5 frames 0.57 m ahead, made a stop line; steered along the grid until it
        was forgotten, the follower turned hard left into the other lane and stopped for good behind a parked
        robot (realistic, seed 11: 54 % in band). The curve's lane estimates there were too weak (0.3-0.55) to
        say it was a curve."""
        if not self.p.road.approach_on_grid:
            return None
        self.approach_on_grid = self.approach_on_grid or self.p.driving.straight(turning_radps)
        if not self.approach_on_grid:
            return None  # in a bend: the trail or the lane steers
        road, offset = self.lanes.grid_lane(pose, self.odom.distance, lane)
        return None if offset is None else (offset, wrap_angle(pose.theta - road))

    def _trail_curvature(self) -> Optional[float]:
        """Pure pursuit on the trail from where we will be once the commands in flight have acted."""
        ahead = self.odom.predict(self.p.robot.delay_s)
        return self.trail.curvature(ahead, self.p.trail.lookahead_m)
