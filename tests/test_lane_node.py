"""The lane service as a real process behind a real router: frames in, estimates out."""

from __future__ import annotations

import time

import cv2

from shared import keys, schema
from shared.bus import Node
from tests.lane_frames import DATA, camera_info
from tests.lane_frames import rows as lane_rows
from tests.procs import MAIN_PYTHON


def lane_service(router, spawn, row: dict):
    """The lane service started behind the router, with a fixture frame and the CameraInfo it was rendered with."""
    proc = spawn([MAIN_PYTHON, "-m", "services.lane"], "lane", router.env)
    return proc, cv2.imread(str(DATA / row["file"])), camera_info(row["camera"])


def test_lane_node_answers_every_frame_with_its_seq(router, spawn):
    row = next(r for r in lane_rows() if r["role"] == "stop")
    proc, bgr, info = lane_service(router, spawn, row)
    with Node("test", router.args(), handle_signals=False) as node:
        lanes = node.subscribe(keys.LANE)
        images, infos = node.publisher(keys.CAMERA_IMAGE), node.publisher(keys.CAMERA_INFO)
        got = {}
        deadline = time.monotonic() + 30
        seq = 40
        # Latest-only images may be dropped while the service starts: resend until answered.
        while time.monotonic() < deadline and not any(m.valid for m in got.values()):
            assert proc.alive(), proc.output()
            infos.put(info)
            seq += 1
            encoding = "jpeg" if seq % 2 else "bgr8"
            data = cv2.imencode(".jpg", bgr)[1].tobytes() if encoding == "jpeg" else bgr.tobytes()
            images.put(schema.Image(seq=seq, stamp=seq * 0.05, width=640, height=480, encoding=encoding, data=data))
            msg = lanes.recv(timeout=0.5)
            while msg is not None:
                got[msg.msg.seq] = msg.msg
                msg = lanes.take()
        answered = [m for m in got.values() if m.valid]
        assert answered, f"no valid LaneEstimate; got {list(got.values())[:3]}\n{proc.output()[-2000:]}"
        est = answered[0]
        assert 40 < est.seq <= seq and est.stamp == est.seq * 0.05
        assert abs(est.lateral_offset_m - row["lane_offset_m"]) < 0.02
        assert est.stop_line_distance_m is not None
        assert abs(est.stop_line_distance_m - row["stop_line_distance_m"]) < 0.05
        assert est.confidence > 0 and est.processing_ms > 0


def test_lane_node_without_camera_info_says_so(router, spawn):
    proc = spawn([MAIN_PYTHON, "-m", "services.lane"], "lane", router.env)
    bgr = cv2.imread(str(DATA / "lane_udem1_0004.jpg"))
    with Node("test", router.args(), handle_signals=False) as node:
        lanes = node.subscribe(keys.LANE)
        images = node.publisher(keys.CAMERA_IMAGE)
        deadline, msg, seq = time.monotonic() + 30, None, 0
        while msg is None and time.monotonic() < deadline:
            assert proc.alive(), proc.output()
            seq += 1
            images.put(schema.Image(seq=seq, width=640, height=480, data=bgr.tobytes()))
            msg = lanes.recv(timeout=0.5)
        assert msg is not None, proc.output()
        assert not msg.msg.valid and msg.msg.status == "no_camera_info" and msg.msg.seq <= seq


def test_lane_node_hears_our_commands_and_fits_remembered_markings(router, spawn):
    """planner.cmd reaches the lane service: driving on, it fits markings remembered from earlier frames;
    with no command heard it fits each frame alone."""
    row = next(r for r in lane_rows() if r["role"] != "stop" and r.get("tile_kind") == "straight")
    proc, bgr, info = lane_service(router, spawn, row)
    with Node("test", router.args(), handle_signals=False) as node:
        lanes = node.subscribe(keys.LANE)
        images, infos = node.publisher(keys.CAMERA_IMAGE), node.publisher(keys.CAMERA_INFO)
        commands = node.publisher(keys.PLANNER_CMD)
        got: dict[int, schema.LaneEstimate] = {}

        def send(seq: int, command: bool) -> None:
            infos.put(info)
            if command:  # what the planner answered the last frame with: creep on, straight
                commands.put(schema.Command(seq=seq - 1, stamp=(seq - 1) / 30, linear_mps=0.2, angular_radps=0.0))
            images.put(schema.Image(seq=seq, stamp=seq / 30, width=640, height=480, data=bgr.tobytes()))
            msg = lanes.recv(timeout=0.5)
            while msg is not None:
                got[msg.msg.seq] = msg.msg
                msg = lanes.take()

        deadline, seq = time.monotonic() + 30, 0
        while time.monotonic() < deadline and not any(m.valid for m in got.values()):
            assert proc.alive(), proc.output()
            seq += 1
            send(seq, command=False)
        assert got and all(m.remembered_points == 0 for m in got.values()), "no command heard, yet a memory"
        first = seq
        # The same frame again and again while "driving": the markings seen before are behind us now,
        # out of view, and recalled.
        while time.monotonic() < deadline and not any(m.remembered_points > 0 for s, m in got.items() if s > first):
            assert proc.alive(), proc.output()
            seq += 1
            send(seq, command=True)
        used = [m for s, m in got.items() if s > first and m.remembered_points > 0]
        assert used, f"no remembered markings used after {seq - first} frames with commands\n{proc.output()[-2000:]}"
