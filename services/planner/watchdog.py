"""Freshness of inputs: each source is fed with the time it last spoke; past the timeout it is stale.

The clock is whatever the caller passes: the core uses frame stamps (sim time)
so replays are deterministic, the node uses a monotonic wall clock for the lane
(if lane frames stop, no stamp advances and only the wall clock can tell).
"""

from __future__ import annotations

from typing import Optional


class Watchdog:
    def __init__(self, timeout_s: float):
        if timeout_s <= 0:
            raise ValueError("watchdog timeout must be positive")
        self.timeout_s = timeout_s
        self._last: dict[str, float] = {}

    def feed(self, source: str, t: float) -> None:
        # Never move backwards: an out-of-order message must not make a source look older.
        prev = self._last.get(source)
        self._last[source] = t if prev is None else max(prev, t)

    def forget(self, source: str) -> None:
        self._last.pop(source, None)

    def last(self, source: str) -> Optional[float]:
        return self._last.get(source)

    def fresh(self, source: str, now: float) -> bool:
        t = self._last.get(source)
        return t is not None and now - t <= self.timeout_s

    def fresh_sources(self, now: float) -> list[str]:
        return [s for s in self._last if self.fresh(s, now)]

    def stale(self, now: float) -> list[str]:
        """Sources seen once and silent since for longer than the timeout."""
        return [s for s in self._last if not self.fresh(s, now)]
