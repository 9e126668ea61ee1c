"""tools.pipeline: router, children from the process table, liveliness, stopping, exit codes and logs."""

import io
import os
import sys
import time

import pytest

from shared import bus, keys
from tools.pipeline import Pipeline, PipelineError, RouterBusy

PEER = [sys.executable, "-m", "tests.bus_peer", "--rounds", "1000"]


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_a_pipeline_waits_for_liveliness_reaches_its_own_router_and_stops_everything(tmp_path):
    with Pipeline(log_dir=tmp_path) as pipe:
        assert pipe.endpoint.startswith("tcp/127.0.0.1:") and pipe.endpoint != bus.DEFAULT_ROUTER
        peer = pipe.spawn("peer", PEER, alive_key=keys.alive_key("peer"))
        pipe.wait_alive(timeout=20)
        with bus.Node("test", pipe.bus_args(), handle_signals=False) as node:
            lanes = node.subscribe(keys.LANE)
            assert lanes.recv(timeout=10) is not None, "the child publishes on this pipeline's router"
        pids = [c.pid for c in pipe.children.values()]
    codes = pipe.exit_codes()
    assert set(codes) == {"router", "peer"} and None not in codes.values(), codes
    assert all(_gone(pid) for pid in pids)
    assert (tmp_path / "peer.log").exists() and peer.log_path == tmp_path / "peer.log"


def test_a_child_that_dies_before_it_is_up_is_named_with_its_last_lines(tmp_path):
    with Pipeline(log_dir=tmp_path) as pipe:
        pipe.spawn("doomed", [sys.executable, "-c", "import sys; print('no camera here'); sys.exit(3)"],
                   alive_key=keys.alive_key("doomed"))
        with pytest.raises(PipelineError, match="doomed exited with code 3 before it came up") as err:
            pipe.wait_alive(timeout=20)
        assert "no camera here" in str(err.value)
        assert pipe.exited() == [("doomed", 3)] and pipe.exited() == [], "each exit is reported once"


def test_a_table_entry_starts_with_its_extra_args_and_console_lines_are_prefixed(tmp_path):
    console = io.StringIO()
    with Pipeline(console=console) as pipe:
        lane = pipe.start("lane", ["--no-such-flag"])
        assert lane.argv[1:] == ["-m", "services.lane", "--no-such-flag"]
        assert lane.wait(30) == 2
    text = console.getvalue()
    assert "pipeline | starting lane:" in text
    assert "    lane | " in text and "--no-such-flag" in text


def test_a_busy_endpoint_is_refused_and_a_deadline_stops_a_child(tmp_path):
    with Pipeline(log_dir=tmp_path, deadline_s=1.0) as pipe:
        with pytest.raises(RouterBusy, match="already listens"):
            Pipeline(pipe.endpoint).start_router()
        sleeper = pipe.spawn("sleeper", [sys.executable, "-c", "import time; time.sleep(60)"])
        time.sleep(2.5)
        assert not sleeper.alive() and sleeper.overran
        with pytest.raises(ValueError, match="already a child"):
            pipe.spawn("sleeper", [sys.executable, "-c", "pass"])
