"""The planner's state machine as data: states, events and the transitions between them.

The table is the single source of truth: the planner core looks transitions up
in it, the tests iterate over it, and the README's table is generated from it
(`python -m services.planner.state_machine`). Events are conditions the core
evaluates on every frame; they are offered to the machine in ``EVENT_PRIORITY``
order and the first one with a transition from the current state fires, so
safety events (stale inputs, a leader too close) always win.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

# --- states ------------------------------------------------------------------

MOVING_IN_LANE = "MOVING_IN_LANE"  # lane following at cruise speed, leader not (yet) in view
FOLLOWING = "FOLLOWING"  # lane following, speed set to hold the gap to the leader
STOPPED = "STOPPED"  # zero command; the reason says why
APPROACHING_INTERSECTION = "APPROACHING_INTERSECTION"  # stop line ahead: slow down, count down to it
# Standing at the stop line: for the rules' pause, and while the leader's manoeuvre is not yet known.
WAITING_AT_STOP_LINE = "WAITING_AT_STOP_LINE"
TURNING_LEFT = "TURNING_LEFT"  # Bézier path through the intersection, pure pursuit on odometry
TURNING_RIGHT = "TURNING_RIGHT"
GOING_STRAIGHT = "GOING_STRAIGHT"

STATES = (MOVING_IN_LANE, FOLLOWING, STOPPED, APPROACHING_INTERSECTION, WAITING_AT_STOP_LINE, TURNING_LEFT,
          TURNING_RIGHT, GOING_STRAIGHT)
INITIAL = MOVING_IN_LANE  # the paper's start: a correct spawn in the lane
IN_LANE = (MOVING_IN_LANE, FOLLOWING, APPROACHING_INTERSECTION)
MANOEUVRES = (TURNING_LEFT, TURNING_RIGHT, GOING_STRAIGHT)
MOVING = IN_LANE + MANOEUVRES

# --- reasons for STOPPED -------------------------------------------------------

INPUTS_STALE = "inputs_stale"  # no fresh lane estimate, or no fresh tracker, for the watchdog time
LANE_LOST = "lane_lost"  # lane estimates keep coming but say "no estimate"
LEADER_TOO_CLOSE = "leader_too_close"
LEADER_LOST = "leader_lost"  # trackers are running but none has seen the leader for a while, nor on a search
OBSTACLE_AHEAD = "obstacle_ahead"  # a detector sees an obstacle (a duckie) in our lane close ahead

# --- events --------------------------------------------------------------------

EV_INPUTS_STALE = "inputs_stale"
EV_LANE_LOST = "lane_lost"
EV_LEADER_TOO_CLOSE = "leader_too_close"
EV_LEADER_LOST = "leader_lost"
EV_OBSTACLE_AHEAD = "obstacle_ahead"
EV_REACHED_STOP_LINE = "reached_stop_line"  # the axle is at the stop line
EV_AT_STOP_LINE_LEFT = "at_stop_line_left"  # at the line, the pause over, and the queue says LEFT
EV_AT_STOP_LINE_RIGHT = "at_stop_line_right"
EV_AT_STOP_LINE_STRAIGHT = "at_stop_line_straight"
EV_MANOEUVRE_DONE = "manoeuvre_done"  # the end of the intersection path is reached
EV_RESUME_LEFT = "resume_left"  # all clear again, with a turn interrupted halfway: finish it
EV_RESUME_RIGHT = "resume_right"
EV_RESUME_STRAIGHT = "resume_straight"
EV_ALL_CLEAR = "all_clear"  # no reason to be stopped any more
EV_STOP_LINE_NEAR = "stop_line_near"
EV_STOP_LINE_FORGOTTEN = "stop_line_forgotten"  # approaching, and the line turned out false (not seen again)
EV_LEADER_SEEN = "leader_seen"
EV_LEADER_UNSEEN = "leader_unseen"  # not seen for a short grace time (not yet "lost")

EVENT_PRIORITY = (
    EV_INPUTS_STALE,
    EV_LANE_LOST,
    EV_LEADER_TOO_CLOSE,
    EV_OBSTACLE_AHEAD,
    EV_LEADER_LOST,
    EV_REACHED_STOP_LINE,
    EV_AT_STOP_LINE_LEFT,
    EV_AT_STOP_LINE_RIGHT,
    EV_AT_STOP_LINE_STRAIGHT,
    EV_MANOEUVRE_DONE,
    EV_RESUME_LEFT,
    EV_RESUME_RIGHT,
    EV_RESUME_STRAIGHT,
    EV_ALL_CLEAR,
    EV_STOP_LINE_NEAR,
    EV_STOP_LINE_FORGOTTEN,
    EV_LEADER_SEEN,
    EV_LEADER_UNSEEN,
)
EVENTS = EVENT_PRIORITY

# The event for reaching the stop line with each action at the head of the queue.
AT_STOP_LINE = {"LEFT": EV_AT_STOP_LINE_LEFT, "RIGHT": EV_AT_STOP_LINE_RIGHT, "STRAIGHT": EV_AT_STOP_LINE_STRAIGHT}
RESUME = {"LEFT": EV_RESUME_LEFT, "RIGHT": EV_RESUME_RIGHT, "STRAIGHT": EV_RESUME_STRAIGHT}

# Which stop reasons each event sets; the reason of any other state is "".
STOP_REASON = {
    EV_INPUTS_STALE: INPUTS_STALE,
    EV_LANE_LOST: LANE_LOST,
    EV_LEADER_TOO_CLOSE: LEADER_TOO_CLOSE,
    EV_LEADER_LOST: LEADER_LOST,
    EV_OBSTACLE_AHEAD: OBSTACLE_AHEAD,
}


@dataclass(frozen=True)
class Transition:
    src: tuple[str, ...]
    event: str
    dst: str
    why: str  # one line for the README


TABLE: tuple[Transition, ...] = (
    # Safety first: from anywhere that moves (and from STOPPED, to update the reason).
    Transition(STATES, EV_INPUTS_STALE, STOPPED, "no fresh lane or tracker input for the watchdog time"),
    Transition(IN_LANE + (STOPPED,), EV_LANE_LOST, STOPPED,
               "lane estimates say 'no estimate' for too long and the leader's trail does not reach ahead "
               "(intersection paths do not need the lane)"),
    Transition(STATES, EV_LEADER_TOO_CLOSE, STOPPED, "gap below the stop distance"),
    # Inside an intersection too: a stop there resumes the same path once clear.
    Transition(STATES, EV_OBSTACLE_AHEAD, STOPPED,
               "a detector sees an obstacle (duckie) in our lane within the stop distance, in several frames; "
               "clears once it has not been seen for the hold time"),
    Transition((MOVING_IN_LANE, STOPPED), EV_LEADER_LOST, STOPPED,
               "leader not seen for too long, and searched for along the lane (and through the intersection "
               "with its turn) for the search distance at the search speed; FOLLOWING has dropped to "
               "MOVING_IN_LANE by then, and an approach or a turn in progress is finished first"),
    # Intersections.
    Transition((APPROACHING_INTERSECTION,), EV_REACHED_STOP_LINE, WAITING_AT_STOP_LINE,
               "the axle at the stop line: stand for the rules' pause (intersection.pause_s, may be 0) and "
               "until the leader's manoeuvre is known, at most intersection.wait_s"),
    Transition((WAITING_AT_STOP_LINE,), EV_AT_STOP_LINE_LEFT, TURNING_LEFT,
               "the pause is over and the queue says LEFT (after the wait: the detector's best guess, counted)"),
    Transition((WAITING_AT_STOP_LINE,), EV_AT_STOP_LINE_RIGHT, TURNING_RIGHT,
               "the pause is over and the queue says RIGHT"),
    Transition((WAITING_AT_STOP_LINE,), EV_AT_STOP_LINE_STRAIGHT, GOING_STRAIGHT,
               "the pause is over and the queue says STRAIGHT"),
    Transition(MANOEUVRES, EV_MANOEUVRE_DONE, MOVING_IN_LANE, "end of the intersection path"),
    Transition((STOPPED,), EV_RESUME_LEFT, TURNING_LEFT, "all clear, finish the interrupted left turn"),
    Transition((STOPPED,), EV_RESUME_RIGHT, TURNING_RIGHT, "all clear, finish the interrupted right turn"),
    Transition((STOPPED,), EV_RESUME_STRAIGHT, GOING_STRAIGHT, "all clear, finish the interrupted crossing"),
    # Recovering and following.
    Transition((STOPPED,), EV_ALL_CLEAR, MOVING_IN_LANE, "every stop reason has cleared"),
    Transition((MOVING_IN_LANE, FOLLOWING), EV_STOP_LINE_NEAR, APPROACHING_INTERSECTION,
               "a stop line within the approach distance"),
    Transition((APPROACHING_INTERSECTION,), EV_STOP_LINE_FORGOTTEN, MOVING_IN_LANE,
               "the line was not seen again while the camera must still see it: a false sighting (something "
               "red), forgotten; back to the lane (and to FOLLOWING, the leader in view)"),
    Transition((MOVING_IN_LANE,), EV_LEADER_SEEN, FOLLOWING, "a tracker sees the leader"),
    Transition((FOLLOWING,), EV_LEADER_UNSEEN, MOVING_IN_LANE, "leader out of view for the grace time"),
)


def transitions() -> dict[tuple[str, str], Transition]:
    """The table expanded to one entry per (state, event)."""
    out: dict[tuple[str, str], Transition] = {}
    for row in TABLE:
        for src in row.src:
            key = (src, row.event)
            if key in out:
                raise ValueError(f"two transitions for {key}")
            out[key] = row
    return out


_EXPANDED = transitions()


def next_state(state: str, event: str) -> Optional[str]:
    """The state ``event`` leads to from ``state``, or None when it does not apply."""
    row = _EXPANDED.get((state, event))
    return row.dst if row else None


def first_applicable(state: str, events: set[str]) -> Optional[str]:
    """The highest-priority event among ``events`` that has a transition from ``state``."""
    for event in EVENT_PRIORITY:
        if event in events and (state, event) in _EXPANDED:
            return event
    return None


class StateMachine:
    """Current state and stop reason; ``offer`` fires at most one transition."""

    def __init__(self, state: str = INITIAL):
        if state not in STATES:
            raise ValueError(f"unknown state {state!r}")
        self.state = state
        self.reason = ""

    def offer(self, events: set[str]) -> Optional[str]:
        """Fire the first applicable event; returns it (None when nothing applies).

        A transition to the same state with the same reason is not a change and
        returns None, so a caller looping until quiet terminates.
        """
        event = first_applicable(self.state, events)
        if event is None:
            return None
        dst = _EXPANDED[(self.state, event)].dst
        reason = STOP_REASON.get(event, "") if dst == STOPPED else ""
        if dst == self.state and reason == self.reason:
            return None
        self.state, self.reason = dst, reason
        return event


def markdown_table() -> str:
    rows = ["| from | event | to | why |", "|---|---|---|---|"]
    for row in TABLE:
        src = "any state" if set(row.src) == set(STATES) else ", ".join(row.src)
        dst = f"{row.dst} ({STOP_REASON[row.event]})" if row.dst == STOPPED else row.dst
        rows.append(f"| {src} | `{row.event}` | {dst} | {row.why} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())
