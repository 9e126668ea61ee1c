"""Leader bookkeeping the events read: how long it has been out of view, and the too-close latch."""

from __future__ import annotations

from typing import Optional

from services.planner.params import Gap
from services.planner.params import Leader as LeaderParams
from services.planner.trackers import Leader


class LeaderWatch:
    def __init__(self, gap: Gap, leader: LeaderParams):
        self.gap, self.leader = gap, leader
        self.started_at: Optional[float] = None  # the first frame: "unseen" counts from there
        self.last_seen: Optional[float] = None
        self.measured_at: Optional[float] = None  # the frame time of its last measurement (not the filter coasting)
        self.seen_at_odometer: Optional[float] = None  # the distance driven when it was last seen
        self.started_at_odometer = 0.0
        self.too_close = False
        self.search_over = False  # the search has given up on it, until it is seen again

    def start(self, now: float, odometer: float) -> None:
        if self.started_at is None:
            self.started_at, self.started_at_odometer = now, odometer

    def saw(self, now: float, odometer: float, measured_at: float) -> None:
        self.last_seen, self.seen_at_odometer, self.measured_at = now, odometer, measured_at
        self.search_over = False

    def judge_search(self, leader: Optional[Leader], now: float, odometer: float,
                     lane_invalid_for_s: Optional[float], lane_lost_s: float) -> None:
        """Give the search up once it has driven ``search_m`` since the leader was last seen, or once it has
        lost the lane: the search keeps the lane, and off it there is nothing to search along (a search that
        drove on with the trail's guess through a bend it did not see would leave the road). Latched: a lane
        that comes and goes off the road does not restart it."""
        if not self._lost(leader, now):
            return
        lane_gone = lane_invalid_for_s is not None and lane_invalid_for_s > lane_lost_s
        if self.driven_unseen(odometer) > self.leader.search_m or lane_gone:
            self.search_over = True

    def unseen_for(self, now: float) -> float:
        return now - (self.last_seen if self.last_seen is not None else self.started_at)

    def driven_unseen(self, odometer: float) -> float:
        """Metres driven since the leader was last seen (or since the start)."""
        return odometer - (self.seen_at_odometer if self.seen_at_odometer is not None else self.started_at_odometer)

    def searching(self, leader: Optional[Leader], now: float) -> bool:
        """Seen before, out of view for ``lost_s`` now: look for it at the search speed. Not sooner: most
        losses (a bend, the leader's turn) end within it, and a follower slowed as soon as the leader left
        the view fell back far enough to miss its next turn (tests/test_planner_closed_loop.py, seed 1)."""
        return self.last_seen is not None and self._lost(leader, now)

    def _lost(self, leader: Optional[Leader], now: float) -> bool:
        """Not there, and out of view for longer than ``lost_s``."""
        return leader is None and self.unseen_for(now) > self.leader.lost_s

    def judge_gap(self, leader: Optional[Leader], now: float) -> None:
        """Latch "too close" below ``gap.too_close_m``, release it above ``gap.resume_m``."""
        if leader is not None and now - leader.seen_at <= self.gap.too_close_fresh_s:
            # Judged on a measurement, not on the filter coasting: through a turn the straight-line
            # distance shrinks, and half a second of that closing rate extrapolated reads as "too close".
            if leader.distance_m < self.gap.too_close_m:
                self.too_close = True
            elif leader.distance_m > self.gap.resume_m:
                self.too_close = False

    def forget_if_lost(self, leader: Optional[Leader], now: float) -> None:
        if self.too_close and self._lost(leader, now):
            self.too_close = False  # cannot be too close to what is gone; "lost" takes over
