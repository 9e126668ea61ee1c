"""What entering a state does, besides being in it: lay or end the intersection path, reset controllers.

Called once per transition that fires, in the order they fire. Each action
here used to hide in the step; none happens anywhere else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

from services.planner import state_machine as sm
from services.planner.command import CommandLaw
from services.planner.lane_watch import LaneWatch
from services.planner.manoeuvre import ActionQueue, ManoeuvreDetector
from services.planner.params import PlannerParams
from services.planner.stop_line import StopLineCountdown
from services.planner.turns import LEFT, RIGHT, STRAIGHT, PurePursuit, plan_through
from shared import schema
from shared.odometry import Odometry, Pose

ACTION_STATE = {LEFT: sm.TURNING_LEFT, RIGHT: sm.TURNING_RIGHT, STRAIGHT: sm.GOING_STRAIGHT}
STATE_ACTION = {state: action for action, state in ACTION_STATE.items()}
AT_STOP_LINE_EVENTS = frozenset(sm.AT_STOP_LINE.values())


@dataclass
class Crossing:
    """The intersection path being driven, and what the crossings so far came to."""

    path: Optional[PurePursuit] = None
    started_at: Optional[float] = None  # frame time the path was laid
    waiting_since: Optional[float] = None  # frame time we first stood at this intersection's line
    at_rest_since: Optional[float] = None  # ... and first came to rest there (the rules' full stop)
    done: int = 0
    turns: list[str] = field(default_factory=list)  # the action taken at each intersection, in order


class EnterActions:
    def __init__(self, p: PlannerParams, queue: ActionQueue, detector: ManoeuvreDetector,
                 stop_lines: StopLineCountdown, lanes: LaneWatch, odom: Odometry, law: CommandLaw):
        self.p, self.queue, self.detector = p, queue, detector
        self.stop_lines, self.lanes, self.odom, self.law = stop_lines, lanes, odom, law
        self.crossing = Crossing()

    def enter(self, before: str, event: str, state: str, now: float, pose: Pose, lane: schema.LaneEstimate) -> None:
        """``event`` took the machine from ``before`` to ``state``."""
        if event in AT_STOP_LINE_EVENTS:
            action = self.queue.pop() or self.p.intersection.default_action
            if ACTION_STATE[action] != state:  # the queue changed between event and transition: keep them in step
                action = STATE_ACTION[state]
            self.detector.line_passed()
            self.start_path(action, pose, lane, now)
        elif event == sm.EV_MANOEUVRE_DONE:
            crossing = self.crossing
            self.lanes.new_street()
            crossing.done += 1
            crossing.turns.append(crossing.path.path.action if crossing.path else "?")
            self.stop_lines.crossed(self.odom.distance)
            crossing.path = None
            self.law.lane_ctl.reset()
        elif state == sm.WAITING_AT_STOP_LINE and self.crossing.waiting_since is None:
            self.crossing.waiting_since = now  # kept through a stop there: the pause is not served twice
        elif state == sm.STOPPED:
            self.law.speed.reset()
        if state == sm.MOVING_IN_LANE and before == sm.STOPPED:
            self.law.lane_ctl.reset()

    def start_path(self, action: str, pose: Pose, lane: schema.LaneEstimate, now: float) -> None:
        """Lay the Bézier path for ``action`` through the intersection ahead, from the stop line."""
        ip = self.p.intersection
        rem = self.stop_lines.remaining(self.odom.distance) or 0.0
        # The road is the grid direction nearest the lane estimate's road (only which of four it is: the
        # estimate is weakest at a stop line), or nearest our heading without one; the lane centre is where
        # good estimates last put it.
        if self.p.road.use_grid:
            road, offset = self.lanes.grid_lane(pose, self.odom.distance, lane)
        else:
            road = pose.theta - (lane.heading_rad if lane.valid else 0.0)
            offset = self.lanes.grid.offset_of(pose.x, pose.y, road, self.odom.distance, self.p.road.memory_m)
        if offset is None:
            offset = lane.lateral_offset_m if lane.valid else 0.0
        ahead = max(0.0, rem) + ip.entry_offset_m
        # The intersection frame: on the right-lane centre at the tile edge, along the road.
        ex = pose.x + ahead * math.cos(road) + offset * math.sin(road)
        ey = pose.y + ahead * math.sin(road) - offset * math.cos(road)
        at_line = self.detector.leader_at_line() if ip.entry_from_leader else None
        if at_line is not None:
            # Where the leader crossed the line: on the lane centre, along the road, whatever our lane
            # estimate says this close to the line. Keep our own countdown for the distance to it.
            lx, ly, road = at_line
            ex = lx + ip.entry_offset_m * math.cos(road)
            ey = ly + ip.entry_offset_m * math.sin(road)
            ahead = max(0.0, (ex - pose.x) * math.cos(road) + (ey - pose.y) * math.sin(road))
        path = plan_through(action, Pose(ex, ey, road), lead_in_m=ahead + 0.05, tile_m=ip.tile_m,
                            lane_offset_m=ip.lane_offset_m, run_out_m=ip.run_out_m)
        self.crossing.path = PurePursuit(path, ip.lookahead_m.of(action), ip.finish_m, run_out_m=ip.run_out_m)
        self.crossing.started_at = now
        self.crossing.waiting_since = self.crossing.at_rest_since = None
        self.stop_lines.taken()
