"""Recordings of bus traffic: a file of msgpack records, replayable and readable offline.

Layout: one header map, then one record per message, each a msgpack array
``[key, received_wall_time, payload]`` with the payload exactly as it was on the
bus, so a recording replays through the same decoder (and old recordings keep
decoding, since schemas only grow). A record cut off by a crash ends the read
cleanly: everything before it is kept.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Iterator, Optional

import msgpack

from shared import keys, schema

FORMAT = "duckiefollow-recording"
FORMAT_VERSION = 1


class RecordingError(ValueError):
    pass


@dataclass
class Record:
    key: str
    t: float  # wall clock when received
    payload: bytes

    def decode(self) -> schema.Message:
        topic = keys.topic_for_key(self.key)
        if topic is None:
            raise schema.SchemaError(self.key, "<key>", "no topic in the key registry matches this key")
        return schema.decode(self.payload, topic.type, self.key)


class RecordingWriter:
    def __init__(self, path: str | Path, meta: Optional[dict] = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO = open(self.path, "wb")
        self._packer = msgpack.Packer(use_bin_type=True)
        header = {"format": FORMAT, "version": FORMAT_VERSION, "schema_version": schema.SCHEMA_VERSION,
                  "created": time.time(), "meta": meta or {}}
        self._file.write(self._packer.pack(header))
        self.count = 0

    def write(self, key: str, payload: bytes, t: Optional[float] = None) -> None:
        self._file.write(self._packer.pack([key, time.time() if t is None else t, payload]))
        self.count += 1

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_header(path: str | Path) -> dict:
    with open(path, "rb") as fh:
        unpacker = msgpack.Unpacker(fh, raw=False)
        try:
            header = next(unpacker)
        except (StopIteration, msgpack.exceptions.ExtraData, ValueError) as err:
            raise RecordingError(f"{path}: empty or not a recording ({err})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise RecordingError(f"{path}: not a {FORMAT} file")
    return header


def read_recording(path: str | Path) -> Iterator[Record]:
    """Every record in order. A truncated last record is skipped, not an error."""
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"recording not found: {path}")
    read_header(path)
    with open(path, "rb") as fh:
        unpacker = msgpack.Unpacker(fh, raw=False, max_bin_len=schema.MAX_PAYLOAD_BYTES)
        next(unpacker)
        for item in unpacker:
            if not (isinstance(item, list) and len(item) == 3 and isinstance(item[0], str)):
                raise RecordingError(f"{path}: record #{unpacker.tell()} is not [key, t, payload]")
            yield Record(item[0], float(item[1]), bytes(item[2]))


@dataclass
class Frame:
    image: schema.Image
    info: schema.CameraInfo
    truth: Optional[schema.GroundTruth]


def frames_with_truth(path: str | Path, robot: str = keys.DEFAULT_ROBOT) -> Iterator[Frame]:
    """Camera frames matched by seq with their ground truth (and the latest camera info)."""
    image_key = keys.CAMERA_IMAGE.key(robot)
    info_key = keys.CAMERA_INFO.key(robot)
    truth_key = keys.SIM_TRUTH.key(robot)
    info: Optional[schema.CameraInfo] = None
    images: dict[int, schema.Image] = {}
    truths: dict[int, schema.GroundTruth] = {}
    for record in read_recording(path):
        if record.key == info_key:
            info = record.decode()
        elif record.key == image_key:
            img = record.decode()
            images[img.seq] = img
        elif record.key == truth_key:
            gt = record.decode()
            truths[gt.seq] = gt
        else:
            continue
        # Emit every frame that has both parts; keep memory bounded.
        for seq in sorted(set(images) & set(truths)):
            if info is not None:
                yield Frame(images.pop(seq), info, truths.pop(seq))
        if len(images) > 64:
            images.pop(min(images))
        if len(truths) > 64:
            truths.pop(min(truths))
    if info is not None:
        for seq in sorted(images):
            yield Frame(images[seq], info, truths.get(seq))
