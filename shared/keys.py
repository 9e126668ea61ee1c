"""The key registry: every key expression on the bus, its message type and rate.

tap, record, compose and the README read this table; no other module spells a
key. Keys are namespaced by robot so that several followers (a convoy) can
share one bus.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Optional

from shared import schema

ROOT = "duckiefollow"
DEFAULT_ROBOT = "follower"


@dataclass(frozen=True)
class Topic:
    name: str  # short id used in code and docs
    pattern: str  # key expression with {robot} / {tracker} placeholders
    type: type[schema.Message]
    rate: str  # expected rate, for people and for tap --hz
    latest_only: bool = False  # images: a slow consumer keeps only the newest
    doc: str = ""

    def key(self, robot: str = DEFAULT_ROBOT, tracker: str = "*") -> str:
        return self.pattern.format(robot=robot, tracker=tracker)

    def matches(self, key: str) -> bool:
        return self._regex().fullmatch(key) is not None

    def _regex(self) -> re.Pattern:
        escaped = re.escape(self.pattern).replace(r"\{robot\}", "[^/]+").replace(r"\{tracker\}", "[^/]+")
        return re.compile(escaped)


CAMERA_IMAGE = Topic(
    "camera.image", ROOT + "/{robot}/camera/image", schema.Image, "every frame", latest_only=True,
    doc="What the robot's camera sees.",
)
CAMERA_INFO = Topic(
    "camera.info", ROOT + "/{robot}/camera/info", schema.CameraInfo, "on start, on change and 1 Hz",
    doc="Intrinsics and mounting of that camera.",
)
LANE = Topic(
    "lane", ROOT + "/{robot}/lane", schema.LaneEstimate, "every frame",
    doc="Lane pose and stop line from the lane detector.",
)
TRACKER_TARGET = Topic(
    "tracker.target", ROOT + "/{robot}/tracker/{tracker}/target", schema.Target, "every frame (found or not)",
    doc="The leader as one tracker sees it.",
)
PLANNER_CMD = Topic(
    "planner.cmd", ROOT + "/{robot}/planner/cmd", schema.Command, "every frame",
    doc="Speed and yaw rate answering a frame seq.",
)
PLANNER_STATE = Topic(
    "planner.state", ROOT + "/{robot}/planner/state", schema.PlannerState, "on change and 1 Hz",
    doc="State machine state, action queue, tracker in use.",
)
SIM_TRUTH = Topic(
    "sim.truth", ROOT + "/sim/truth", schema.GroundTruth, "every frame",
    doc="Ground truth, for evaluation, datasets and tests only: no driving service reads it.",
)
SIM_EPISODE = Topic(
    "sim.episode", ROOT + "/sim/episode", schema.EpisodeEvent, "reset, done, collision",
    doc="Episode events.",
)

TOPICS: tuple[Topic, ...] = (
    CAMERA_IMAGE, CAMERA_INFO, LANE, TRACKER_TARGET, PLANNER_CMD, PLANNER_STATE, SIM_TRUTH, SIM_EPISODE,
)

# Not streams: a queryable (request/reply) and liveliness tokens.
SIM_CONTROL = ROOT + "/sim/control"  # EpisodeRequest -> EpisodeStatus
ALIVE = ROOT + "/alive/{robot}/{node}"  # liveliness token of each running node


def alive_key(node: str, robot: str = DEFAULT_ROBOT) -> str:
    return ALIVE.format(robot=robot, node=node)


def tracker_alive_key(robot: str = DEFAULT_ROBOT, tracker: str = "*") -> str:
    return alive_key(f"tracker/{tracker}", robot)


def tracker_name_of(key: str) -> Optional[str]:
    """The tracker name in a target key or a tracker liveliness key, else None."""
    parts = key.split("/")
    if "tracker" in parts:
        i = parts.index("tracker")
        if i + 1 < len(parts):
            return parts[i + 1]
    return None


def topic_for_key(key: str) -> Optional[Topic]:
    for topic in TOPICS:
        if topic.matches(key):
            return topic
    return None


def markdown_table() -> str:
    """The registry as a README table."""
    rows = ["| key expression | message | rate | what |", "|---|---|---|---|"]
    for t in TOPICS:
        rows.append(f"| `{t.pattern}` | {t.type.__name__} | {t.rate} | {t.doc} |")
    rows.append(f"| `{SIM_CONTROL}` | EpisodeRequest → EpisodeStatus | queryable | Reset or ask the sim. |")
    rows.append(f"| `{ALIVE}` | liveliness token | while running | One per node. |")
    return "\n".join(rows)
