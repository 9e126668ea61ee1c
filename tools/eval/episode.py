"""One recorded episode read back: every message of the bus, decoded and indexed by frame.

An episode folder (as the runner writes it) holds ``recording.mcap`` (the bus,
shared.recording's MCAP; older runs have ``recording.dfrec``, which reads alike),
``summary.json`` (the sim's own scorecard, with the map's layout under ``map``)
and ``episode.json`` (the episode's spec as the suite gave it). Only the
recording is needed: the map falls back to a default tile size.

Messages that fail to decode are counted in ``undecodable``, never raised: a
recording of a faulty run is exactly the one to read.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Optional

from shared import keys, schema
from shared.recording import Record, read_header, read_recording

RECORDING = "recording.mcap"
LEGACY_RECORDING = "recording.dfrec"  # episode folders written before the runner recorded MCAP
SUMMARY = "summary.json"
SPEC = "episode.json"
DEFAULT_TILE_SIZE_M = 0.585  # gym-duckietown's road_tile_size when a map does not set its own


@dataclass
class MapLayout:
    """The map as the sim loaded it: tile size and each tile's kind, for tile indices and top-down plots."""

    name: str = ""
    tile_size_m: float = DEFAULT_TILE_SIZE_M
    tiles: list[dict] = field(default_factory=list)  # {"i", "j", "kind", "drivable"}
    objects: list[dict] = field(default_factory=list)  # {"kind", "x", "y"} static objects, planar metres

    def tile_of(self, x: float, y: float) -> tuple[int, int]:
        """The tile index (i, j) of a planar point, as the sim's GroundTruth.tile counts them (j grows with -y)."""
        return int(x // self.tile_size_m), int(-y // self.tile_size_m)

    @classmethod
    def from_dict(cls, data: Optional[dict]) -> "MapLayout":
        if not data:
            return cls()
        return cls(name=str(data.get("name", "")), tile_size_m=float(data.get("tile_size_m", DEFAULT_TILE_SIZE_M)),
                   tiles=list(data.get("tiles", [])), objects=list(data.get("objects", [])))


@dataclass
class Episode:
    """Messages of one episode. Per-frame tables are keyed by the frame's seq; lists keep arrival order."""

    truths: list[schema.GroundTruth] = field(default_factory=list)  # in seq order
    lanes: dict[int, schema.LaneEstimate] = field(default_factory=dict)
    targets: dict[str, dict[int, schema.Target]] = field(default_factory=lambda: defaultdict(dict))  # tracker ->
    sightings: dict[str, dict[int, schema.Sightings]] = field(default_factory=lambda: defaultdict(dict))
    commands: dict[int, schema.Command] = field(default_factory=dict)  # the last Command answering each seq
    states: list[schema.PlannerState] = field(default_factory=list)  # as published (on change and 1 Hz)
    infos: list[schema.CameraInfo] = field(default_factory=list)
    events: list[schema.EpisodeEvent] = field(default_factory=list)
    images: dict[int, schema.Image] = field(default_factory=dict)  # the frames that were recorded (subsampled)
    undecodable: dict[str, int] = field(default_factory=lambda: defaultdict(int))  # key -> count
    map: MapLayout = field(default_factory=MapLayout)
    summary: dict = field(default_factory=dict)  # the sim's, when the folder has one
    spec: dict = field(default_factory=dict)  # the episode as the suite described it
    header: dict = field(default_factory=dict)

    @property
    def lockstep(self) -> bool:
        return bool(self.infos and self.infos[-1].lockstep)

    @property
    def trackers(self) -> list[str]:
        return sorted(self.targets)

    def truth_by_seq(self) -> dict[int, schema.GroundTruth]:
        return {t.seq: t for t in self.truths}

    def state_at(self, wall_time: float) -> Optional[schema.PlannerState]:
        """The planner state in force at a wall time (the last one published before it)."""
        last = None
        for state in self.states:
            if state.wall_time > wall_time:
                break
            last = state
        return last


def add_records(episode: Episode, records: Iterable[Record]) -> Episode:
    """Fold recorded messages into an episode; also used by tests that build a recording in memory."""
    for record in records:
        topic = keys.topic_for_key(record.key)
        if topic is None:
            episode.undecodable[record.key] += 1
            continue
        try:
            msg = record.decode()
        except schema.SchemaError:
            episode.undecodable[record.key] += 1
            continue
        add_message(episode, msg)
    episode.truths.sort(key=lambda t: t.seq)
    return episode


def add_message(episode: Episode, msg: schema.Message) -> None:
    """One decoded message into its table."""
    if isinstance(msg, schema.GroundTruth):
        episode.truths.append(msg)
    elif isinstance(msg, schema.LaneEstimate):
        episode.lanes[msg.seq] = msg
    elif isinstance(msg, schema.Target):
        episode.targets[msg.tracker][msg.seq] = msg
    elif isinstance(msg, schema.Sightings):
        episode.sightings[msg.tracker][msg.seq] = msg
    elif isinstance(msg, schema.Command):
        episode.commands[msg.seq] = msg
    elif isinstance(msg, schema.PlannerState):
        episode.states.append(msg)
    elif isinstance(msg, schema.CameraInfo):
        episode.infos.append(msg)
    elif isinstance(msg, schema.EpisodeEvent):
        episode.events.append(msg)
    elif isinstance(msg, schema.Image):
        episode.images[msg.seq] = msg


def recording_file(folder: Path) -> Path:
    """An episode folder's recording: recording.mcap, or an older run's recording.dfrec (the MCAP path when
    there is neither)."""
    legacy = folder / LEGACY_RECORDING
    return legacy if legacy.exists() and not (folder / RECORDING).exists() else folder / RECORDING


def load(folder: str | Path) -> Episode:
    """Read an episode folder (or a recording file alone, in either format)."""
    path = Path(folder)
    recording = recording_file(path) if path.is_dir() else path
    folder = recording.parent
    episode = Episode(header=read_header(recording))
    add_records(episode, read_recording(recording))
    if (folder / SUMMARY).exists():
        episode.summary = json.loads((folder / SUMMARY).read_text())
        episode.map = MapLayout.from_dict(episode.summary.get("map"))
    if (folder / SPEC).exists():
        episode.spec = json.loads((folder / SPEC).read_text())
    return episode


def load_with_sightings(folder: str | Path, tracker: str) -> Episode:
    """``load``, for tools that replay a detector's sightings: a ValueError when it recorded none."""
    episode = load(folder)
    if not episode.sightings.get(tracker):
        raise ValueError(f"no {tracker} detections recorded (tracker.objects)")
    return episode
