"""benchmarks/realtime_trackers.py --frames: recorded frames become a realtime camera on the bus."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import pytest

from benchmarks import realtime_trackers as bench
from shared import keys, recording, schema
from shared.bus import Node
from tests import lane_frames


def _recording(path: Path, with_info: bool = True) -> tuple[Path, int]:
    """What an evaluation records: half-size JPEG frames now and then, a lockstep CameraInfo."""
    rows = lane_frames.rows()[:4]
    with recording.open_writer(path) as writer:
        if with_info:
            info = lane_frames.camera_info(rows[0]["camera"], lockstep=True)
            writer.write(keys.CAMERA_INFO.key(), schema.encode(info))
        for i, row in enumerate(rows):
            small = cv2.resize(cv2.imread(str(lane_frames.DATA / row["file"])), None, fx=0.5, fy=0.5)
            image = schema.Image(seq=10 * i, stamp=i / 3, width=small.shape[1], height=small.shape[0],
                                 encoding="jpeg", data=cv2.imencode(".jpg", small)[1].tobytes())
            writer.write(keys.CAMERA_IMAGE.key(), schema.encode(image))
    return path, len(rows)


def test_recorded_half_size_jpegs_come_back_as_the_sims_full_size_bgr8(tmp_path):
    path, n = _recording(tmp_path / "episode.mcap")
    images, info = bench.recorded_frames(path, limit=100)
    assert len(images) == n and info.width == 640 and info.height == 480
    for image in images:
        image.check()
        assert (image.encoding, image.width, image.height) == ("bgr8", info.width, info.height)
    assert len(bench.recorded_frames(path, limit=2)[0]) == 2


def test_a_recording_without_camera_info_is_refused_by_name(tmp_path):
    path, _ = _recording(tmp_path / "no_info.mcap", with_info=False)
    with pytest.raises(recording.RecordingError, match="no_info.mcap.*CameraInfo no"):
        bench.recorded_frames(path, limit=10)


def test_the_recorded_camera_sends_renumbered_frames_and_a_realtime_camera_info(router, tmp_path):
    images, info = bench.recorded_frames(_recording(tmp_path / "episode.mcap")[0], limit=10)
    with Node("test", router.args(), handle_signals=False) as node:
        frames = node.subscribe(keys.CAMERA_IMAGE)
        infos = node.subscribe(keys.CAMERA_INFO)
        time.sleep(0.5)  # the subscriptions declared at the router first
        camera = bench.RecordedCamera(node, images, info, fps=30.0)
        camera.start()
        seqs, deadline = [], time.monotonic() + 20.0
        while len(seqs) < 12 and time.monotonic() < deadline:
            got = frames.recv(timeout=1.0)
            if got is not None:
                seqs.append(got.msg.seq)
                assert got.msg.stamp == pytest.approx(got.msg.seq / 30.0)
        camera.halt.set()
        camera.join(timeout=5.0)
        assert not camera.is_alive()
        got_info = infos.recv(timeout=2.0)
    # Looped past the four recorded frames, numbered on from 0 in order (latest-only may skip, never repeat).
    assert len(seqs) >= 12 and seqs == sorted(set(seqs)) and seqs[-1] >= 11
    assert got_info is not None and got_info.msg.lockstep is False
