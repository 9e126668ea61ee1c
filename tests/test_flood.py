"""Bad traffic through real processes: a router, the lane service and the planner (no sim: this test feeds
them valid camera frames), and a separate process publishing thousands of bad payloads of every kind on
every key the two subscribe to (benchmarks/flood.py publish). Both must stay up, count every bad payload on
its key, and keep answering frames (one Command per frame) during the flood and after it.
"""

from __future__ import annotations

import json
import threading
import time

import pytest

from benchmarks.flood import counted, expected_counts, flood_keys, publisher_argv
from shared import bus, keys, schema

SERVICES = ["lane", "planner"]
COUNT = 2000  # per key: 250 of each of the eight kinds on the image key, 333 of each of six on the others
FRAME_HZ = 10.0
W, H = 320, 240


class Feeder(threading.Thread):
    """A camera: CameraInfo now and then and a frame every 1/FRAME_HZ s, until stopped."""

    def __init__(self, node: bus.Node):
        super().__init__(daemon=True)
        self.images, self.infos = node.publisher(keys.CAMERA_IMAGE), node.publisher(keys.CAMERA_INFO)
        self.stop_event = threading.Event()
        self.seq = 0

    def run(self) -> None:
        pixels = bytes(W * H * 3)
        while not self.stop_event.is_set():
            stamp = self.seq / FRAME_HZ
            if self.seq % 10 == 0:
                self.infos.put(schema.CameraInfo(seq=self.seq, stamp=stamp, width=W, height=H,
                                                 K=[160.0, 0.0, 160.0, 0.0, 160.0, 120.0, 0.0, 0.0, 1.0],
                                                 camera_height_m=0.1, camera_pitch_rad=0.26))
            self.images.put(schema.Image(seq=self.seq, stamp=stamp, width=W, height=H, data=pixels))
            self.seq += 1
            self.stop_event.wait(1.0 / FRAME_HZ)


def _answered(cmds: list[float], t0: float, t1: float) -> int:
    return sum(t0 <= t < t1 for t in cmds)


@pytest.mark.timeout(120)
def test_lane_and_planner_survive_a_flood_count_it_and_keep_answering(router, tmp_path):
    pipe = router.pipeline
    procs = {name: pipe.start(name) for name in SERVICES}
    fkeys = flood_keys(SERVICES)
    # camera image and info, our commands (the lane's memory hears them), lane, a tracker's target, a detector's objects
    assert len(fkeys) == 6, fkeys
    cmds: list[float] = []
    with bus.Node("test-flood", router.args(), handle_signals=False) as node:
        feeder = Feeder(node)
        try:
            node.subscribe_raw(keys.PLANNER_CMD.key(), lambda sample: cmds.append(time.time()))
            pipe.wait_alive(SERVICES, timeout=60)
            feeder.start()
            deadline = time.monotonic() + 30
            while len(cmds) < 10 and time.monotonic() < deadline:
                time.sleep(0.1)
            assert len(cmds) >= 10, "no Commands before the flood:\n" + procs["planner"].output()[-2000:]
            t0 = time.time()
            time.sleep(3.0)
            baseline_hz = _answered(cmds, t0, time.time()) / (time.time() - t0)
            before = node.node_stats()
            assert {"lane", "planner"} <= set(before)

            report = tmp_path / "publisher.json"
            flooder = pipe.spawn("flood", publisher_argv(fkeys, COUNT, report, max_big=2))
            assert flooder.wait(60) == 0, flooder.output()[-2000:]
            sent = json.loads(report.read_text())
            f0, f1 = sent["t_start"], max(sent["t_end"], sent["t_start"] + 2.0)  # at least 2 s of frames
            time.sleep(max(0.0, f1 - time.time()) + 3.0)
            t2 = time.time()

            for name, proc in procs.items():
                assert proc.alive(), f"{name} died in the flood:\n{proc.output()[-3000:]}"
            assert sent["sent"] == {key: COUNT for key in fkeys}
            expected = expected_counts(SERVICES, sent["sent"])
            assert expected["lane"] == {keys.CAMERA_IMAGE.key(): COUNT, keys.CAMERA_INFO.key(): COUNT,
                                        keys.PLANNER_CMD.key(): COUNT}
            assert len(expected["planner"]) == 4  # lane, target, objects, camera info
            deadline = time.monotonic() + 15
            while (got := counted(SERVICES, before, node.node_stats(), expected)) != expected \
                    and time.monotonic() < deadline:
                time.sleep(0.3)
            assert got == expected

            during_hz = _answered(cmds, f0, f1) / (f1 - f0)
            after_hz = _answered(cmds, f1 + 1.0, t2) / (t2 - f1 - 1.0)
            rates = f"baseline {baseline_hz:.1f} Hz, flood {during_hz:.1f} Hz, after {after_hz:.1f} Hz"
            print(rates, f"({sum(sent['sent'].values())} bad payloads in {sent['seconds']:.2f} s)")
            assert during_hz >= 0.5 * baseline_hz, rates  # loose: a loaded CI box; the benchmark asks 90 %
            assert after_hz >= 0.8 * baseline_hz, rates
        finally:
            feeder.stop_event.set()
            if feeder.is_alive():
                feeder.join(2.0)
            for name in (*SERVICES, "flood"):  # by pid; the router goes with the fixture, after this node
                if name in pipe.children:
                    pipe.children[name].stop()
