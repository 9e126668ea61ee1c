"""The tracker service as a real process on a real router: frames in, Targets out."""

from __future__ import annotations

import time

import numpy as np
import pytest

from shared import keys, schema
from shared.bus import Node
from tests.procs import MAIN_PYTHON
from tests.synthetic_marker import render_marker, sim_like_camera

CAMERA = sim_like_camera()


def camera_info() -> schema.CameraInfo:
    return schema.CameraInfo(width=CAMERA.width, height=CAMERA.height, K=CAMERA.K.reshape(-1).tolist(),
                             camera_height_m=CAMERA.height_m, camera_pitch_rad=CAMERA.pitch_rad)


def image(bgr: np.ndarray, seq: int) -> schema.Image:
    return schema.Image(seq=seq, stamp=seq / 30.0, width=bgr.shape[1], height=bgr.shape[0], data=bgr.tobytes())


def start_tracker(spawn, router, name: str, *extra: str):
    return spawn([MAIN_PYTHON, "-m", "services.tracker", "aruco", "--name", name, *extra],
                 f"tracker-{name}", router.env)


def wait_alive(node: Node, names: list[str], procs, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    wanted = {keys.tracker_alive_key(tracker=n) for n in names}
    while time.monotonic() < deadline:
        if wanted <= set(node.alive(keys.tracker_alive_key())):
            return
        time.sleep(0.2)
    raise AssertionError("trackers never came up:\n" + "\n".join(p.output()[-2000:] for p in procs))


def exchange(node, cam_pub, img_pub, targets, frames: dict[int, np.ndarray], timeout: float = 10.0):
    """Publish each frame (re-sending until answered) and collect the Target per seq."""
    got: dict[tuple[str, int], schema.Target] = {}
    for seq, bgr in frames.items():
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            cam_pub.put(camera_info())
            img_pub.put(image(bgr, seq))
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                received = targets.recv(timeout=0.1)
                if received is not None:
                    got[(received.msg.tracker, received.msg.seq)] = received.msg
            if any(s == seq for _, s in got):
                break
    return got


def test_two_named_trackers_answer_every_frame_with_its_seq(router, spawn):
    marker = render_marker(CAMERA, 0.4, 0.1, 0.0, marker_id=3, drop_m=0.03)
    blank = np.full((CAMERA.height, CAMERA.width, 3), 120, np.uint8)
    # Two ArUco trackers side by side under different names, as the planner's hot swap runs them.
    procs = [start_tracker(spawn, router, "front", "--marker-id", "3"),
             start_tracker(spawn, router, "spare", "--marker-id", "3", "--marker-size", "0.10")]
    with Node("test", router.args(), handle_signals=False) as node:
        targets = node.subscribe(keys.TRACKER_TARGET, key_expr=keys.TRACKER_TARGET.key(tracker="*"))
        cam_pub = node.publisher(keys.CAMERA_INFO)
        img_pub = node.publisher(keys.CAMERA_IMAGE)
        wait_alive(node, ["front", "spare"], procs)
        # A first frame answered means the CameraInfo sent before it had time to
        # arrive too (two keys, no order between them): then the frames that count.
        exchange(node, cam_pub, img_pub, targets, {6: blank})
        got = exchange(node, cam_pub, img_pub, targets, {7: marker, 8: blank})

    front = got.get(("front", 7))
    assert front is not None, f"no target for seq 7 from 'front'; got {sorted(got)}"
    assert front.found and front.tracker == "front"
    assert front.distance_m == pytest.approx(0.4, abs=0.02)
    assert front.bearing_rad == pytest.approx(0.1, abs=0.02)
    assert front.distance_bin == 1 and len(front.corners) == 4 and front.box is not None
    # The same image with a marker said to be twice as big is twice as far.
    spare = got.get(("spare", 7))
    assert spare is not None and spare.distance_m == pytest.approx(2 * front.distance_m, rel=0.01)
    # Nothing to see is still an answer, so the planner can tell it from a dead tracker.
    nothing = got.get(("front", 8))
    assert nothing is not None and not nothing.found and nothing.distance_bin == -1


def test_a_real_sim_frame_through_the_service(router, spawn):
    from tests.test_aruco_sim_frames import load

    bgr, info, truth = load("mid_straight")
    proc = start_tracker(spawn, router, "aruco")
    with Node("test", router.args(), handle_signals=False) as node:
        targets = node.subscribe(keys.TRACKER_TARGET, key_expr=keys.TRACKER_TARGET.key(tracker="aruco"))
        info_pub = node.publisher(keys.CAMERA_INFO)
        img_pub = node.publisher(keys.CAMERA_IMAGE)
        wait_alive(node, ["aruco"], [proc])
        got = None
        deadline = time.monotonic() + 10
        # The first frame may beat the first CameraInfo to the tracker (two keys,
        # two subscriptions), and that frame is rightly found=false: resend until found.
        while (got is None or not got.found) and time.monotonic() < deadline:
            info_pub.put(info)
            img_pub.put(image(bgr, 1234))
            received = targets.recv(timeout=0.5)
            if received is not None and received.msg.seq == 1234:
                got = received.msg
    assert got is not None, proc.output()[-2000:]
    assert got.found and got.distance_m == pytest.approx(truth.leader_distance_m, abs=0.02)
    assert abs(got.bearing_rad - truth.leader_bearing_rad) < 0.01
