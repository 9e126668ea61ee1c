"""Episode control from the bus: the ``sim/control`` queryable's side.

Zenoh answers queries on its own threads, but the GL context (and so every
reset) belongs to the sim's main thread. Status is answered at once from the
snapshot the main loop keeps; a reset is queued for the loop, and the query
waits for it to be done.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass, field
from typing import Callable, Optional

from shared import schema

RESET_WAIT_S = 60.0


@dataclass
class ResetJob:
    request: schema.EpisodeRequest
    done: threading.Event = field(default_factory=threading.Event)
    reply: Optional[schema.EpisodeStatus] = None


class Control:
    def __init__(self, status_fn: Callable[[], schema.EpisodeStatus]):
        self._status_fn = status_fn
        self.jobs: "queue.Queue[ResetJob]" = queue.Queue()

    def handle(self, request: schema.EpisodeRequest) -> schema.EpisodeStatus:
        if request.action == "status":
            return self._status_fn()
        job = ResetJob(request)
        self.jobs.put(job)
        if not job.done.wait(RESET_WAIT_S):
            return schema.EpisodeStatus(ok=False, error=f"reset not done within {RESET_WAIT_S:.0f} s")
        return job.reply

    def pending(self) -> bool:
        return not self.jobs.empty()
