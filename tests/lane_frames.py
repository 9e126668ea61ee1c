"""The lane fixture frames (tests/data/lane, written by benchmarks/lane_fixtures.py): their rows of truth and
the CameraInfo each frame was rendered with."""

from __future__ import annotations

import json
from pathlib import Path

from shared import schema

DATA = Path(__file__).parent / "data/lane"


def rows() -> list[dict]:
    """frames.jsonl: one dict per frame (file, role, camera, truth)."""
    return [json.loads(line) for line in (DATA / "frames.jsonl").read_text().splitlines() if line.strip()]


def camera_info(cam: dict, lockstep: bool = False) -> schema.CameraInfo:
    """A row's ``camera`` as the sim would send it."""
    return schema.CameraInfo(width=cam["width"], height=cam["height"], K=cam["K"], D=cam["D"],
                             camera_height_m=cam["camera_height_m"], camera_pitch_rad=cam["camera_pitch_rad"],
                             camera_forward_m=cam["camera_forward_m"], lockstep=lockstep)
