import logging
import sys
import time

from shared import bus, keys, schema
from tests.samples import examples


def _collect(node, subs, until, timeout=15.0):
    got = {}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not until(got):
        for sub in subs:
            item = sub.take()
            if item is not None:
                got.setdefault(item.topic.name, item)
        time.sleep(0.01)
    return got


def test_two_processes_exchange_every_message_type_through_a_router(router, spawn):
    with bus.Node("test", router.args(), handle_signals=False) as node:
        subs = [node.subscribe(topic) for topic in keys.TOPICS]
        peer = spawn([sys.executable, "-m", "tests.bus_peer", "--rounds", "100"], "peer", env=router.env)
        got = _collect(node, subs, lambda g: len(g) == len(keys.TOPICS))
        peer.stop()
    assert set(got) == {t.name for t in keys.TOPICS}, peer.output()
    samples = examples()
    for name, item in got.items():
        expected = samples[item.msg.__class__.__name__]
        received = item.msg
        if isinstance(received, schema.Stamped):
            assert received.wall_time > 0, "the publisher stamps wall_time"
            expected.wall_time = received.wall_time
        assert received == expected, name
        assert keys.topic_for_key(item.key) is item.topic


def test_running_subscriber_counts_malformed_logs_once_per_kind_and_keeps_going(router, spawn, caplog):
    caplog.set_level(logging.WARNING)
    with bus.Node("test", router.args(), handle_signals=False) as node:
        lanes = node.subscribe(keys.LANE)
        peer = spawn([sys.executable, "-m", "tests.bus_peer", "--rounds", "15", "--garbage"], "peer", env=router.env)
        good = 0
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and peer.alive():
            if lanes.recv(timeout=0.2) is not None:
                good += 1
        peer.wait(10)
        while lanes.recv(timeout=0.3) is not None:
            good += 1
        stats = node.stats[keys.LANE.key()]
    assert good >= 10, "valid messages kept flowing between the malformed ones"
    assert stats.malformed >= 20, stats
    assert stats.received == stats.malformed + good + stats.dropped_stale
    warnings = [r for r in caplog.records if "malformed" in r.getMessage()]
    assert len(warnings) == 2, [r.getMessage() for r in warnings]  # one per kind: not msgpack, wrong type


def test_images_are_latest_only_for_a_slow_consumer(router):
    with bus.Node("pub", router.args(), handle_signals=False) as a, \
            bus.Node("sub", router.args(), handle_signals=False) as b:
        images = b.subscribe(keys.CAMERA_IMAGE)
        lanes = b.subscribe(keys.LANE)
        time.sleep(0.5)
        image_pub, lane_pub = a.publisher(keys.CAMERA_IMAGE), a.publisher(keys.LANE)
        time.sleep(0.5)
        for seq in range(30):
            image_pub.put(schema.Image(seq=seq, width=2, height=2, data=bytes(12)))
            lane_pub.put(schema.LaneEstimate(seq=seq, valid=False))
        time.sleep(1.0)
        assert images.pending() == 1 and images.take().msg.seq == 29
        assert [lanes.take().msg.seq for _ in range(lanes.pending())] == list(range(30))


def test_a_lossless_publisher_blocks_where_a_latest_only_topic_would_drop(router):
    # Zenoh drops a latest-only topic's message on a congested link (a newer one follows); the lockstep sim
    # must lose no frame, so its camera publisher blocks instead. Every frame of a burst of full-size
    # images then reaches a FIFO subscriber, in order.
    import zenoh

    with bus.Node("pub", router.args(), handle_signals=False) as a, \
            bus.Node("sub", router.args(), handle_signals=False) as b:
        images = b.subscribe(keys.CAMERA_IMAGE, latest_only=False)
        time.sleep(0.5)
        assert a.publisher(keys.CAMERA_IMAGE)._zpub.congestion_control == zenoh.CongestionControl.DROP
        pub = a.publisher(keys.CAMERA_IMAGE, lossless=True)
        assert pub._zpub.congestion_control == zenoh.CongestionControl.BLOCK
        time.sleep(0.5)
        frame = bytes(640 * 480 * 3)
        for seq in range(40):
            pub.put(schema.Image(seq=seq, width=640, height=480, data=frame))
        deadline = time.monotonic() + 15
        while images.pending() < 40 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert [images.take().msg.seq for _ in range(images.pending())] == list(range(40))


def _within(seconds: float, condition) -> bool:
    """Whether ``condition()`` comes true within ``seconds`` (a token takes a moment through the router, longer
    on a loaded machine: 0.5 s was not always enough beside an evaluation run)."""
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def test_liveliness_token_follows_the_node(router):
    aruco = keys.tracker_alive_key(tracker="aruco")
    with bus.Node("watcher", router.args(), handle_signals=False) as watcher:
        seen = []
        watcher.watch_alive(keys.alive_key("tracker/*"), lambda key, alive: seen.append((key, alive)))
        with bus.Node("tracker/aruco", router.args(), handle_signals=False):
            assert _within(5.0, lambda: watcher.alive(keys.alive_key("tracker/*")) == [aruco])
        assert _within(5.0, lambda: len(seen) >= 2)
    assert seen == [(aruco, True), (aruco, False)]


def test_request_reply_and_bad_requests_get_an_error_reply(router):
    with bus.Node("server", router.args(), handle_signals=False) as server, \
            bus.Node("client", router.args(), handle_signals=False) as client:
        server.queryable(keys.SIM_CONTROL, schema.EpisodeRequest,
                         lambda req: schema.EpisodeStatus(ok=True, map_name=req.map_name),
                         lambda text: schema.EpisodeStatus(ok=False, error=text))
        time.sleep(0.3)
        reply = client.request(keys.SIM_CONTROL, schema.EpisodeRequest(action="status", map_name="udem1"),
                               schema.EpisodeStatus)
        assert reply.ok and reply.map_name == "udem1"
        bad = client.request(keys.SIM_CONTROL, schema.Command(linear_mps=0, angular_radps=0), schema.EpisodeStatus)
        assert not bad.ok and "action" in bad.error


def test_config_defaults_to_a_local_router_with_multicast_off(monkeypatch):
    for name in ("DUCKIEFOLLOW_CONNECT", "DUCKIEFOLLOW_LISTEN", "DUCKIEFOLLOW_MODE", "DUCKIEFOLLOW_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    conf = bus.zenoh_config()
    assert '"client"' in conf.get_json("mode")
    assert bus.DEFAULT_ROUTER in conf.get_json("connect/endpoints")
    assert conf.get_json("scouting/multicast/enabled") == "false"
    monkeypatch.setenv("DUCKIEFOLLOW_CONNECT", "tcp/10.0.0.9:7447,tcp/10.0.0.8:7447")
    assert "10.0.0.8" in bus.zenoh_config().get_json("connect/endpoints")


def test_missing_config_file_is_a_clear_error(tmp_path):
    import argparse

    import pytest

    args = argparse.Namespace(connect=None, listen=None, mode="client", cfg=str(tmp_path / "nope.json5"), robot=None)
    with pytest.raises(FileNotFoundError, match="nope.json5"):
        bus.zenoh_config(args)
