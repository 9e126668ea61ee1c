"""The state table's events, evaluated from a snapshot of what the step observed.

A pure function: ``evaluate`` reads a frozen ``Snapshot`` and the parameters
and returns the set of events that hold; it changes nothing. Whatever has to
change for an event to be judged (the too-close latch, forgetting a false stop
line, deciding the action at a stop line) is the planner's bookkeeping, done
before the snapshot is taken.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from services.planner import state_machine as sm
from services.planner.params import PlannerParams

# Where the machine may stop for a leader out of view: an approach or a turn in progress is finished first.
LEADER_LOST_FROM = (sm.MOVING_IN_LANE, sm.FOLLOWING, sm.STOPPED)


@dataclass(frozen=True)
class Snapshot:
    state: str  # the machine's state when the events are judged
    lane_stale: bool  # the node's wall clock saw lane frames stop
    tracker_fresh: bool  # at least one tracker is alive and publishing
    lane_invalid_for_s: Optional[float]  # how long the lane estimate has been missing (None: it is not)
    leader_seen: bool  # the filtered leader is there
    leader_unseen_for_s: float  # since it was last there (or since the start)
    too_close: bool  # the too-close latch
    path_action: Optional[str]  # the intersection path being driven: LEFT/RIGHT/STRAIGHT, None when none
    path_finished: bool  # its end is reached
    path_elapsed_s: float  # since it started
    stop_line_m: Optional[float]  # axle to the confirmed stop line, None when there is none
    line_action: Optional[str]  # waiting at the stop line: the action to go with now; None: wait on
    obstacle_ahead: bool = False  # the obstacle latch: something in our lane close ahead
    leader_search_over: bool = False  # out of view, and the search for it has given up (LeaderWatch)


def reached_stop_line(state: str, stop_line_m: Optional[float], p: PlannerParams) -> bool:
    """Approaching and the axle within ``intersection.trigger_m`` of the line: stand there."""
    return state == sm.APPROACHING_INTERSECTION and stop_line_m is not None and stop_line_m <= p.intersection.trigger_m


def evaluate(s: Snapshot, p: PlannerParams) -> set[str]:
    events: set[str] = set()
    stop = False  # some reason to be stopped holds
    if s.lane_stale or not s.tracker_fresh:
        events.add(sm.EV_INPUTS_STALE)
        stop = True
    if s.lane_invalid_for_s is not None and s.lane_invalid_for_s > p.watchdog.lane_lost_s:
        if s.state not in sm.MANOEUVRES and s.path_action is None:  # an intersection path needs no lane
            events.add(sm.EV_LANE_LOST)
            stop = True
    if s.too_close:
        events.add(sm.EV_LEADER_TOO_CLOSE)
        stop = True
    if s.obstacle_ahead:
        events.add(sm.EV_OBSTACLE_AHEAD)
        stop = True
    if not s.leader_seen and s.leader_search_over and s.state in LEADER_LOST_FROM:
        events.add(sm.EV_LEADER_LOST)
        stop = True
    if not stop:
        if s.path_action is not None:
            events.add(sm.RESUME[s.path_action])
        events.add(sm.EV_ALL_CLEAR)
    if s.stop_line_m is not None and s.stop_line_m <= p.intersection.approach_m:
        events.add(sm.EV_STOP_LINE_NEAR)
    if s.state == sm.APPROACHING_INTERSECTION and s.stop_line_m is None:
        # The countdown forgets a line only when it turned out false (stop_line.py); approaching nothing,
        # the approach's steering along the grid went on for good (loop_obstacles s11: 9 s, then off the road).
        events.add(sm.EV_STOP_LINE_FORGOTTEN)
    if reached_stop_line(s.state, s.stop_line_m, p):
        events.add(sm.EV_REACHED_STOP_LINE)
    if s.state == sm.WAITING_AT_STOP_LINE and s.line_action is not None:
        events.add(sm.AT_STOP_LINE[s.line_action])
    if s.path_action is not None and (s.path_finished or s.path_elapsed_s > p.intersection.max_path_time_s):
        events.add(sm.EV_MANOEUVRE_DONE)
    if s.leader_seen:
        events.add(sm.EV_LEADER_SEEN)
    elif s.leader_unseen_for_s > p.leader.unseen_s:
        events.add(sm.EV_LEADER_UNSEEN)
    return events
