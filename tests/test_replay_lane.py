"""Process replay: a recording's camera frames, replayed into a fresh lane service, give the recorded
LaneEstimates, message for message."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import cv2
import msgspec

from shared import keys, recording, schema
from shared.bus import Node
from tests.lane_frames import DATA, camera_info
from tests.lane_frames import rows as lane_rows
from tests.procs import MAIN_PYTHON, cli

# Differ from run to run by nature: how long the detector took, and when it published.
RUN_DEPENDENT = {"processing_ms", "wall_time"}


def _stop_recorder(proc) -> None:
    proc.child.signal(signal.SIGINT)  # record closes its file on Ctrl-C
    assert proc.wait(15) == 0, proc.output()[-2000:]


def _estimates(path: Path) -> dict[int, dict]:
    """The LaneEstimates in a recording by frame seq, without the fields that differ by run."""
    out = {}
    for rec in recording.read_recording(path):
        if rec.key == keys.LANE.key():
            fields = msgspec.structs.asdict(rec.decode())
            out[fields["seq"]] = {k: v for k, v in fields.items() if k not in RUN_DEPENDENT}
    return out


def test_replayed_frames_give_the_recorded_lane_estimates(router, spawn, tmp_path):
    rows = lane_rows()
    episode, again = tmp_path / "episode.mcap", tmp_path / "again.mcap"
    camera_keys = [keys.CAMERA_IMAGE.key(), keys.CAMERA_INFO.key()]

    # The episode: a lane service answers the fixture frames one by one while everything is recorded.
    lane = spawn([MAIN_PYTHON, "-m", "services.lane"], "lane", router.env)
    recorder = spawn(cli("record", "-o", str(episode), *camera_keys, keys.LANE.key()), "record", env=router.env)
    recorder.wait_output("recording", timeout=20.0)
    time.sleep(0.5)  # its three subscriptions declared at the router before the first frame
    with Node("test", router.args(), handle_signals=False) as node:
        lanes = node.subscribe(keys.LANE)
        images, infos = node.publisher(keys.CAMERA_IMAGE), node.publisher(keys.CAMERA_INFO)
        seq, answered = 0, set()
        for row in rows:
            bgr = cv2.imread(str(DATA / row["file"]))
            data = cv2.imencode(".jpg", bgr)[1].tobytes()
            # Until the service is up a latest-only frame can be lost: send each until it is answered.
            deadline = time.monotonic() + 30
            sent = None
            while sent not in answered:
                assert lane.alive() and time.monotonic() < deadline, lane.output()[-2000:]
                seq = sent = seq + 1
                infos.put(camera_info(row["camera"]))
                images.put(schema.Image(seq=seq, stamp=seq / 30, width=bgr.shape[1], height=bgr.shape[0],
                                        encoding="jpeg", data=data))
                got = lanes.recv(timeout=2.0)
                while got is not None:
                    answered.add(got.msg.seq)
                    got = lanes.take() if got.msg.seq != sent else None
        time.sleep(1.0)  # the last estimate reaches the recorder too (0.3 s was short on a loaded box)
    _stop_recorder(recorder)
    lane.stop()
    recorded = _estimates(episode)
    assert len(recorded) >= len(rows) and sum(e["valid"] for e in recorded.values()) >= len(rows) // 2

    # The replay: a fresh lane service, fed the recording's camera keys in their recorded rhythm.
    fresh = spawn([MAIN_PYTHON, "-m", "services.lane"], "lane-again", router.env)
    fresh.wait_output("lane detector up", timeout=20.0)
    recorder = spawn(cli("record", "-o", str(again), keys.LANE.key()), "record-again", env=router.env)
    recorder.wait_output("recording", timeout=20.0)
    time.sleep(0.5)  # both subscriptions declared at the router before the first frame
    # A quarter of the recorded pace: the lane service keeps only the latest frame, and on a loaded machine a
    # frame that came while it was still busy with the last was dropped at the recorded pace.
    play = spawn(cli("replay", str(episode), "--rate", "0.25", *camera_keys), "replay", env=router.env)
    assert play.wait(60) == 0, play.output()[-2000:]
    time.sleep(0.5)
    _stop_recorder(recorder)
    fresh.stop()

    replayed = _estimates(again)
    assert sorted(replayed) == sorted(recorded), "not every replayed frame was answered, or others were"
    for seq, estimate in recorded.items():
        assert replayed[seq] == estimate, f"frame {seq}: {replayed[seq]} != {estimate}"
