"""Every message that crosses the bus: typed, versioned, msgpack-encoded.

Rules:
- A message is a msgpack map. Fields are only ever added, with a default, so an
  old recording still decodes; a retired field keeps its name and is marked
  deprecated in its comment. Unknown fields are ignored (forward compatible).
- Decoding validates types, shapes and ranges and raises ``SchemaError`` naming
  the key, the field and the fault. Nothing else escapes ``decode``.
- Every message derived from a camera frame carries that frame's ``seq`` and sim
  ``stamp``, and ``wall_time``: the wall clock when it was published (the node
  helper fills it in), so latency and staleness can be measured at any tap.

This module must import in the sim's environment (numpy 1.23, no OpenCV, no
torch), so it depends on msgspec alone.
"""

from __future__ import annotations

import functools
import math
import re
import time
from typing import Annotated, Literal, Optional

import msgspec

SCHEMA_VERSION = 1

# A payload bigger than this is refused before decoding: 640x480 bgr8 is 0.92 MB,
# so this leaves room for 1280x960 and rejects garbage that claims gigabytes. Each topic
# has its own, smaller limit in the key registry (keys.Topic.max_bytes), which a
# subscription applies before it even copies the payload.
MAX_PAYLOAD_BYTES = 8 * 1024 * 1024

# The largest camera frame a message may claim, in pixels (1280x960; the sim sends 640x480).
# Width and height are each at most 4096 too. An Image claiming more is refused before any
# pixel is touched: a JPEG of a few hundred bytes can claim 8192x8192, and decoding it would
# allocate 200 MB and take a second.
MAX_IMAGE_PIXELS = 1280 * 960
MAX_IMAGE_BYTES = MAX_IMAGE_PIXELS * 3  # bgr8 of the largest frame

NonNegInt = Annotated[int, msgspec.Meta(ge=0)]
Unit = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
Positive = Annotated[float, msgspec.Meta(gt=0.0)]
NonNeg = Annotated[float, msgspec.Meta(ge=0.0)]
# Bins: -1 means "unknown"; 0..4 are the paper's five classes (see shared.bins).
Bin = Annotated[int, msgspec.Meta(ge=-1, le=4)]


class SchemaError(ValueError):
    """A payload that is not a valid message: names the key, field and fault."""

    def __init__(self, key: str, field: str, fault: str):
        self.key, self.field, self.fault = key, field, fault
        super().__init__(f"{key or '<no key>'}: field {field!r}: {fault}")

    @property
    def kind(self) -> str:
        """A short label for rate-limited logging: one line per kind of fault. Numbers are left out (indices,
        sizes, byte offsets: ``corners[3][1]`` and ``corners[7][0]`` are one kind, so are "needs 12 bytes" and
        "needs 900 bytes"), so a flood of varied garbage makes a handful of kinds, not one per payload."""
        return _kind(self.field, self.fault)


# A flood of bad payloads repeats the same few faults: their parse (decode) and kind are memoised, so a
# repeat costs a lookup; LRU-bounded, so varied garbage cannot grow them.
_CACHE_SIZE = 1024
_NUMBER = re.compile(r"\d+")


@functools.lru_cache(maxsize=_CACHE_SIZE)
def _kind(field: str, fault: str) -> str:
    return _NUMBER.sub("#", f"{field}: {fault.split(',')[0].split(' - ')[0]}")


TOO_LARGE = "too large"  # the fault of a payload over its limit; its kind is "<payload>: too large"


def too_large(key: str, size: int, limit: int) -> SchemaError:
    """The error for a payload of ``size`` bytes over a ``limit``: a kind of its own, whatever the sizes."""
    return SchemaError(key, "<payload>", f"{TOO_LARGE}, {size} bytes exceeds the {limit}-byte limit")


def _finite_fault(name: str, value) -> Optional[str]:
    if isinstance(value, float) and not math.isfinite(value):
        return f"{name}: must be finite, got {value!r}"
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            fault = _finite_fault(f"{name}[{i}]", item)
            if fault:
                return fault
    return None


def _check_finite(obj, names) -> None:
    """Raise ValueError naming the first of ``names`` whose value (or an item of it) is not finite."""
    for name in names:
        fault = _finite_fault(name, getattr(obj, name))
        if fault:
            raise ValueError(fault)


class Message(msgspec.Struct, kw_only=True, omit_defaults=False):
    """Base of every message. Floats must be finite unless a field opts out by
    naming itself in ``_may_be_nonfinite``."""

    v: int = SCHEMA_VERSION

    _may_be_nonfinite = ()

    def __post_init__(self) -> None:
        _check_finite(self, (n for n in self.__struct_fields__ if n not in self._may_be_nonfinite))
        self.check()

    def check(self) -> None:
        """Cross-field checks; subclasses override and raise ValueError."""


class Stamped(Message, kw_only=True):
    """A message tied to a camera frame: its seq, its sim time and when it left."""

    seq: NonNegInt = 0
    stamp: NonNeg = 0.0  # sim time of the frame, seconds
    wall_time: NonNeg = 0.0  # time.time() at publish


# --- small value types ---------------------------------------------------------


class Pose2D(msgspec.Struct, kw_only=True):
    """A pose on the ground plane, in metres and radians.

    World frame: x east, y north (y = -z of the simulator's [x, 0, z]), theta
    counter-clockwise from +x. Converting from the simulator is the sim's job.
    """

    x: float
    y: float
    theta: float

    def __post_init__(self):
        _check_finite(self, ("x", "y", "theta"))


class Box(msgspec.Struct, kw_only=True):
    """An axis-aligned image box in pixels: (x0, y0) top-left, (x1, y1) bottom-right."""

    x0: float
    y0: float
    x1: float
    y1: float
    label: str = ""

    def __post_init__(self):
        _check_finite(self, ("x0", "y0", "x1", "y1"))
        if self.x1 < self.x0 or self.y1 < self.y0:
            raise ValueError(f"box corners out of order: {self}")


# --- camera ----------------------------------------------------------------------


class Image(Stamped, kw_only=True):
    """One camera frame. ``bgr8`` is raw row-major bytes, ``jpeg`` a JPEG file."""

    width: Annotated[int, msgspec.Meta(ge=1, le=4096)]
    height: Annotated[int, msgspec.Meta(ge=1, le=4096)]
    encoding: Literal["bgr8", "jpeg"] = "bgr8"
    data: bytes

    def check(self) -> None:
        if self.width * self.height > MAX_IMAGE_PIXELS:
            raise ValueError(f"width: more pixels than a frame may have, {self.width}x{self.height} is over "
                             f"{MAX_IMAGE_PIXELS}")
        if self.encoding == "bgr8":
            expected = self.width * self.height * 3
            if len(self.data) != expected:
                raise ValueError(
                    f"data: bgr8 {self.width}x{self.height} needs {expected} bytes, got {len(self.data)}"
                )
        elif not self.data.startswith(b"\xff\xd8"):
            raise ValueError("data: jpeg payload does not start with the JPEG SOI marker")
        else:
            # The size the JPEG itself declares is what a decoder allocates: it must be the size claimed
            # (so within MAX_IMAGE_PIXELS), checked here from the header, before any decoder sees it.
            size = jpeg_size(self.data)
            if size is None:
                raise ValueError("data: jpeg has no frame header (SOF) before its scan")
            if size != (self.width, self.height):
                raise ValueError(f"data: jpeg is {size[0]}x{size[1]}, the message says {self.width}x{self.height}")


# Start-of-frame markers (baseline, progressive, lossless, arithmetic); C4, C8 and CC are other segments.
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_JPEG_MAX_SEGMENTS = 64  # a real encoder's header has a handful (APPn, DQT, SOF, DHT) before SOF


def jpeg_size(data: bytes) -> Optional[tuple[int, int]]:
    """(width, height) from a JPEG's frame header, read by walking its marker segments; None when there is
    none among the first ``_JPEG_MAX_SEGMENTS`` (or before the scan), or the header is cut short. Pure
    Python: the sim's environment has no OpenCV, and nothing is decoded."""
    i, n = 2, len(data)
    for _ in range(_JPEG_MAX_SEGMENTS):
        while i < n and data[i] == 0xFF:  # a marker, after any fill bytes
            i += 1
        if i >= n or data[i - 1] != 0xFF:
            return None
        marker = data[i]
        i += 1
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # standalone markers: no length
            continue
        if marker in (0xD9, 0xDA) or i + 2 > n:  # end of image, or the scan began: no frame header
            return None
        length = int.from_bytes(data[i:i + 2], "big")
        if marker in _JPEG_SOF:
            if length < 7 or i + 7 > n:
                return None
            height = int.from_bytes(data[i + 3:i + 5], "big")
            width = int.from_bytes(data[i + 5:i + 7], "big")
            return width, height
        if length < 2:
            return None
        i += length
    return None


class CameraInfo(Stamped, kw_only=True):
    """Pinhole intrinsics plus how the camera is mounted (ground projection needs both)."""

    width: Annotated[int, msgspec.Meta(ge=1, le=4096)]
    height: Annotated[int, msgspec.Meta(ge=1, le=4096)]
    K: Annotated[list[float], msgspec.Meta(min_length=9, max_length=9)]  # row-major 3x3
    D: list[float] = []  # distortion (plumb bob); empty means none
    camera_height_m: Positive  # optical centre above the ground
    camera_pitch_rad: float  # downward tilt of the optical axis, positive looks down
    camera_forward_m: float = 0.0  # optical centre ahead of the axle centre
    # The source steps only when the Command answering its frame has come (the sim's lockstep
    # clock): nothing downstream need keep a wall-clock deadline, since time waits for it.
    lockstep: bool = False

    def check(self) -> None:
        if self.K[0] <= 0 or self.K[4] <= 0:
            raise ValueError(f"K: focal lengths must be positive, got fx={self.K[0]} fy={self.K[4]}")


# --- perception ------------------------------------------------------------------


class LaneEstimate(Stamped, kw_only=True):
    """Where the follower is in its lane, from the lane detector.

    ``valid`` false means no estimate: ``status`` says why, and the pose fields
    must not be used. Offsets follow the right-lane centre: positive lateral
    offset is to the left of the centre, positive heading is turned left of the
    lane direction.
    """

    valid: bool
    status: str = "ok"  # ok | one_line | no_lines | off_road | wrong_way
    lateral_offset_m: float = 0.0
    heading_rad: float = 0.0
    confidence: Unit = 0.0
    # The lane centre's curvature (1/m, + bends left) at the foot point, and past curvature_change_m
    # ahead along it: a bend that begins or ends ahead (both the same, and 0 m, when the fit has one piece).
    # The default fit pulls its curvature towards a straight road; the map's bends (lane fit.retry_starts)
    # give a bend's own.
    curvature_per_m: float = 0.0
    curvature_ahead_per_m: float = 0.0
    curvature_change_m: NonNeg = 0.0
    stop_line_distance_m: Optional[NonNeg] = None  # None: no stop line seen
    stop_line_length_px: NonNeg = 0.0  # the paper's cue: pixel length of the red line
    yellow_segments: NonNegInt = 0
    white_segments: NonNegInt = 0
    red_segments: NonNegInt = 0
    # Markings remembered from earlier frames (moved by our own commands) that the fit used; 0 when the
    # lane service has heard no command (no planner) or the frame was fitted alone.
    remembered_points: NonNegInt = 0
    processing_ms: NonNeg = 0.0


class Target(Stamped, kw_only=True):
    """What one tracker saw of the leader in one frame; published found or not.

    Angles: bearing is where the leader is, positive to the follower's left;
    yaw is the leader's heading relative to the follower's, positive turned left.
    """

    tracker: str  # the tracker's name, as in its key
    found: bool
    distance_m: NonNeg = 0.0
    bearing_rad: float = 0.0
    yaw_rad: float = 0.0
    distance_bin: Bin = -1
    rotation_bin: Bin = -1
    confidence: Unit = 0.0
    box: Optional[Box] = None
    corners: list[list[float]] = []  # marker corners (x, y) px, when the tracker has them
    reprojection_error_px: NonNeg = 0.0
    processing_ms: NonNeg = 0.0
    # One probability per bin (shared.bins order) when the tracker classifies the
    # bins itself; empty when the bins were computed from distance and yaw.
    distance_bin_probs: Annotated[list[Unit], msgspec.Meta(max_length=5)] = []
    rotation_bin_probs: Annotated[list[Unit], msgspec.Meta(max_length=5)] = []
    # The tracker's own 1-sigma uncertainty of this measurement; 0: not stated (the
    # planner's configured noise for this tracker is used). ``fuse`` weighs by these.
    distance_sigma_m: NonNeg = 0.0
    bearing_sigma_rad: NonNeg = 0.0
    yaw_sigma_rad: NonNeg = 0.0
    # Which leader this is, for a tracker that chooses among several robots in view:
    # track_id counts the leaders it has locked on to (0: a tracker that does not
    # associate, e.g. ArUco follows one marker id). track_event says what happened
    # this frame: "acquired" (a lock: the first, or the lost leader found again),
    # "switched" (a lock after the tracker's memory of the lost one ran out: it may
    # be another robot), "lost" (the tracked one is gone; found is false), "" otherwise.
    track_id: NonNegInt = 0
    track_event: Literal["", "acquired", "switched", "lost"] = ""


class Sighting(msgspec.Struct, kw_only=True):
    """One object a detector saw: the leader, another duckiebot, a duckie.

    Ground-plane position in the follower's camera frame: ``x_m`` ahead, ``y_m`` to
    the left, of the object's centre (where the box's class says it stands).
    """

    label: str  # the detector's class: "duckiebot" | "duckie"
    score: Unit
    box: Box
    distance_m: NonNeg  # ground plane, camera to the object's centre
    bearing_rad: float
    x_m: float
    y_m: float
    yaw_rad: float = 0.0
    is_leader: bool = False

    def __post_init__(self):
        _check_finite(self, ("distance_m", "bearing_rad", "x_m", "y_m", "yaw_rad"))


MAX_SIGHTINGS = 100  # a detector's own cap per image (COCO's maxDets)


class Sightings(Stamped, kw_only=True):
    """Everything one detector saw in one frame, published every frame (empty: nothing)."""

    tracker: str
    objects: Annotated[list[Sighting], msgspec.Meta(max_length=MAX_SIGHTINGS)] = []


# --- control ----------------------------------------------------------------------

# The one command convention, shared by planner and sim: a unicycle. The sim
# turns (v, omega) into wheel commands with the Duckiebot's kinematics.
MAX_SPEED_MPS = 1.2
MAX_OMEGA_RADPS = 8.0


class Command(Stamped, kw_only=True):
    """Drive the follower: forward speed and yaw rate, answering frame ``seq``.

    ``linear_mps`` forward speed in m/s (negative reverses), ``angular_radps``
    yaw rate in rad/s, positive turns left (counter-clockwise seen from above).
    """

    linear_mps: Annotated[float, msgspec.Meta(ge=-MAX_SPEED_MPS, le=MAX_SPEED_MPS)]
    angular_radps: Annotated[float, msgspec.Meta(ge=-MAX_OMEGA_RADPS, le=MAX_OMEGA_RADPS)]
    source: str = ""  # who sent it (planner, teleop, test)


class PlannerState(Stamped, kw_only=True):
    state: str
    reason: str = ""
    queue: list[str] = []  # pending intersection actions, oldest first: LEFT | RIGHT | STRAIGHT
    tracker: str = ""  # tracker in use, "" when none is fresh
    trackers_alive: list[str] = []
    gap_m: Optional[NonNeg] = None
    target_gap_m: NonNeg = 0.0
    intersections_done: NonNegInt = 0
    # stop lines reached with no evidence of the leader's manoeuvre, where the default was taken: a guess
    # (None: a planner from before it was counted, as in older recordings)
    guesses: Optional[NonNegInt] = None


# --- simulator ground truth (evaluation, datasets and tests only) -----------------


class IntersectionEvent(msgspec.Struct, kw_only=True):
    robot: Literal["leader", "follower"]
    kind: Literal["enter", "leave"]
    tile: list[int]  # [i, j] tile indices
    turn: str = ""  # LEFT | RIGHT | STRAIGHT, known on leave (and on enter for the scripted leader)


class GroundTruth(Stamped, kw_only=True):
    follower: Pose2D
    leader: Pose2D
    leader_distance_m: NonNeg  # camera to leader's rear marker centre
    leader_bearing_rad: float
    leader_yaw_rad: float  # leader heading minus follower heading, wrapped to (-pi, pi]
    leader_visible: bool
    leader_box: Optional[Box] = None
    marker_visible: bool = False
    duckie_boxes: list[Box] = []
    lane_offset_m: Optional[float] = None  # follower's signed distance to right-lane centre, + left
    lane_heading_rad: Optional[float] = None
    stop_line_distance_m: Optional[NonNeg] = None  # camera to the next stop line ahead
    tile: list[int] = []
    tile_kind: str = ""
    follower_in_intersection: bool = False
    leader_in_intersection: bool = False
    collision: bool = False
    off_road: bool = False
    events: list[IntersectionEvent] = []
    # Added with the marker-drawing sim: the marker's black-square corners (x, y) px in
    # OpenCV order (top-left, top-right, bottom-right, bottom-left) when visible.
    marker_corners: list[list[float]] = []
    follower_speed_mps: float = 0.0
    leader_speed_mps: float = 0.0
    route_done: bool = False  # the leader has driven its whole route and stopped
    collision_with: str = ""  # what the follower touches while ``collision`` ("leader", "barrier at (x, y)")


class EpisodeEvent(Stamped, kw_only=True):
    kind: Literal["reset", "done", "collision", "off_road", "timeout", "intersection"]
    map_name: str = ""
    seed: int = 0
    route: str = ""
    detail: str = ""


class EpisodeRequest(Message, kw_only=True):
    """Asked of the sim's control queryable."""

    action: Literal["reset", "status"]
    map_name: str = ""  # "" keeps the current map
    seed: Optional[int] = None
    route: Optional[str] = None
    gap_m: Optional[Positive] = None


class EpisodeStatus(Message, kw_only=True):
    """The sim's answer: where the episode stands."""

    ok: bool
    error: str = ""
    map_name: str = ""
    seed: int = 0
    route: str = ""
    clock: str = ""
    seq: NonNegInt = 0
    stamp: NonNeg = 0.0
    leader_intersections: NonNegInt = 0
    follower_intersections: NonNegInt = 0
    done: bool = False


# --- node counters -------------------------------------------------------------------


class KeyCounts(msgspec.Struct, kw_only=True):
    """What one node received on one key (shared.bus.KeyStats): ``malformed`` includes ``too_large``."""

    received: NonNegInt = 0
    malformed: NonNegInt = 0
    too_large: NonNegInt = 0  # over the topic's max_bytes: refused before decoding
    dropped_stale: NonNegInt = 0
    bytes: NonNegInt = 0
    fault_kinds: list[str] = []  # the kinds logged (SchemaError.kind), at most bus.MAX_FAULT_KINDS


class NodeStats(Message, kw_only=True):
    """A node's counters, per key it receives on: the answer of its stats queryable (keys.STATS)."""

    node: str
    pid: NonNegInt = 0
    wall_time: NonNeg = 0.0  # time.time() when it answered
    per_key: dict[str, KeyCounts] = {}


MESSAGE_TYPES: tuple[type[Message], ...] = (
    Image,
    CameraInfo,
    LaneEstimate,
    Target,
    Sightings,
    Command,
    PlannerState,
    GroundTruth,
    EpisodeEvent,
    EpisodeRequest,
    EpisodeStatus,
    NodeStats,
)

_encoder = msgspec.msgpack.Encoder()
_decoders = {cls: msgspec.msgpack.Decoder(cls) for cls in MESSAGE_TYPES}


def stamp_now(msg: Stamped) -> Stamped:
    msg.wall_time = time.time()
    return msg


def encode(msg: Message) -> bytes:
    return _encoder.encode(msg)


def _field_of(error_text: str) -> str:
    # msgspec writes "... - at `$.field[0].sub`"; the path is the field.
    if "- at `$" in error_text:
        path = error_text.rsplit("- at `$", 1)[1].rstrip("`")
        return path.lstrip(".") or "<root>"
    return "<root>"


@functools.lru_cache(maxsize=_CACHE_SIZE)
def _parse_fault(text: str) -> tuple[str, str]:
    """(field, fault) of a msgspec ValidationError's text."""
    fault = text.split(" - at `$")[0]
    field = _field_of(text)
    if "missing required field `" in fault:
        missing = fault.split("missing required field `", 1)[1].split("`", 1)[0]
        field = missing if field == "<root>" else f"{field}.{missing}"
        fault = "missing required field"
    if field == "<root>" and ":" in fault and fault.split(":", 1)[0].isidentifier():
        # Our own __post_init__ faults read "field: what is wrong".
        field, fault = (part.strip() for part in fault.split(":", 1))
    return field, fault


def decode(payload: bytes | bytearray | memoryview, cls: type[Message], key: str = "") -> Message:
    """Bytes to a validated message of type ``cls``, or ``SchemaError``."""
    size = len(payload)
    if size > MAX_PAYLOAD_BYTES:
        raise too_large(key, size, MAX_PAYLOAD_BYTES)
    try:
        msg = _decoders[cls].decode(payload)
    except msgspec.ValidationError as err:
        text = str(err)
        raise SchemaError(key, *_parse_fault(text)) from None
    except msgspec.DecodeError as err:
        raise SchemaError(key, "<payload>", f"not msgpack: {err}") from None
    if msg.v > SCHEMA_VERSION:
        raise SchemaError(key, "v", f"schema version {msg.v} is newer than this code's {SCHEMA_VERSION}")
    return msg
