"""The declared graph: the process table's publishes/subscribes against the registry, the README and,
on a running pipeline (real router, real sim), against what each node declares and sends on the bus."""

from __future__ import annotations

import threading
import time

import pytest
import yaml

from shared import bus, keys
from tools import bus_graph, graph, process_table
from tools.pipeline import Pipeline
from tools.process_table import PROCESSES, REPO
from tools.tap import RateMeter

START_TIMEOUT_S = 60.0  # sim import and construction, on a loaded 2-core box
RATE_WINDOW_S = 5.0
DECLARE_TIMEOUT_S = 30.0  # the admin space, asked until every node's declarations are there


def test_every_declared_name_is_in_the_registry_and_every_subscription_has_a_publisher():
    published = [t for p in PROCESSES for t in p.publishes]
    # One publisher per key: two trackers share a topic, each on its own {tracker} key.
    published_keys = [p.key(t) for p in PROCESSES for t in p.publishes]
    assert len(published_keys) == len(set(published_keys)), "one publisher per key"
    for proc in PROCESSES:
        for name in (*proc.publishes, *proc.subscribes):
            keys.topic(name)  # raises for a name the registry does not know
        for name in proc.serves:
            keys.queryable(name)
        assert not set(proc.subscribes) - set(published), f"{proc.name} subscribes to a topic nobody publishes"
    assert process_table.by_name("aruco").key("tracker.target") == keys.TRACKER_TARGET.key(tracker="aruco")
    assert process_table.by_name("dolo").key("tracker.objects") == keys.TRACKER_OBJECTS.key(tracker="dolo")
    assert process_table.by_name("planner").key("tracker.target") == keys.TRACKER_TARGET.key(tracker="*")


def test_readme_flow_diagram_is_the_process_table():
    text = graph.readme.README.read_text()
    assert graph.readme_with_diagram(text) == text, "run `duckiefollow graph --readme`"


def test_registered_rates_are_the_services_own():
    sim = yaml.safe_load((REPO / "services/sim/defaults.yaml").read_text())
    planner = yaml.safe_load((REPO / "services/planner/defaults.yaml").read_text())
    assert sim["camera"]["info_every_frames"] == keys.CAMERA_INFO_EVERY_FRAMES
    assert planner["node"]["state_hz"] == keys.PLANNER_STATE.rate.hz


class Traffic:
    """Every sample on duckiefollow/**: which keys were seen, and their rates as tap --hz measures them."""

    def __init__(self, node: bus.Node):
        self.keys: set[str] = set()
        self.meter = RateMeter(RATE_WINDOW_S)
        self.lock = threading.Lock()
        node.subscribe_raw(f"{keys.ROOT}/**", self._on_sample)

    def _on_sample(self, sample) -> None:
        key = str(sample.key_expr)
        with self.lock:
            self.keys.add(key)
        self.meter.add(key, 0, True, time.time())

    def seen(self) -> set[str]:
        with self.lock:
            return set(self.keys)


@pytest.mark.sim
def test_each_running_node_declares_and_sends_what_the_table_says(tmp_path):
    declared = {p.name: bus_graph.expected(p) for p in PROCESSES}
    published = set().union(*(d.publishes for d in declared.values()))
    with Pipeline(log_dir=tmp_path) as pipe, bus.Node("test-graph", pipe.bus_args(), handle_signals=False) as node:
        traffic = Traffic(node)  # before the sim starts: its first episode event comes at once
        time.sleep(0.3)
        # Every process of the table, the ones outside the default pipeline (DOLO) too.
        pipe.start_services([p.name for p in PROCESSES], extra={"sim": ["--no-exit-on-done"]})
        pipe.wait_alive(timeout=START_TIMEOUT_S)

        # Declarations, from the router's admin space: each node's own publishers, subscribers, queryables.
        # Asked again until they agree: on a loaded box the router's reply can miss the 2 s of one query
        # (CI once saw no node at all), and a node may declare its last subscriber after its token.
        deadline = time.monotonic() + DECLARE_TIMEOUT_S
        while True:
            problems = bus_graph.differences(PROCESSES, bus_graph.on_bus(node.session, timeout=5.0))
            if not problems or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        assert not problems, "\n".join(problems)

        # Samples: every declared topic flows, and nothing else does.
        deadline = time.monotonic() + 30.0
        while not published <= traffic.seen() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert published <= traffic.seen(), f"never seen: {sorted(published - traffic.seen())}"
        assert traffic.seen() <= published, f"sent but declared by no process: {sorted(traffic.seen() - published)}"

        # Rates: after a whole window, no key runs below the rate the registry gives its topic.
        time.sleep(RATE_WINDOW_S + 1.0)
        rows = traffic.meter.report(time.time())
        for name, child in pipe.children.items():
            assert child.alive(), f"{name} died:\n{child.output()[-2000:]}"
    slow = [(r["key"], r["hz"], r["floor_hz"]) for r in rows if r["slow"]]
    assert not slow, f"below their registered rate (key, Hz, floor): {slow}"
    judged = {r["key"] for r in rows if r["floor_hz"] is not None}
    assert keys.LANE.key() in judged and keys.PLANNER_CMD.key() in judged, rows
