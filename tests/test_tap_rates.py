"""tap --hz against the registry's rates, on made-up arrival times (the live check is tests/test_graph.py)."""

from shared import keys
from tools.tap import RateMeter, rate_line

WINDOW_S = 5.0


def _feed(meter: RateMeter, key: str, hz: float, until: float) -> None:
    t = 0.0
    while t <= until:
        meter.add(key, 100, True, t)
        t += 1.0 / hz


def _rows(rates: dict[str, float], until: float = 8.0) -> dict[str, dict]:
    meter = RateMeter(WINDOW_S)
    for key, hz in rates.items():
        _feed(meter, key, hz, until)
    return {row["key"]: row for row in meter.report(until)}


def test_a_per_frame_topic_below_its_camera_is_flagged_and_one_in_step_is_not():
    rows = _rows({keys.CAMERA_IMAGE.key(): 20.0, keys.LANE.key(): 10.0, keys.PLANNER_CMD.key(): 20.0,
                  keys.SIM_TRUTH.key(): 20.0, keys.CAMERA_INFO.key(): 20.0 / keys.CAMERA_INFO_EVERY_FRAMES})
    lane = rows[keys.LANE.key()]
    assert lane["slow"] and lane["floor_hz"] == 20.0, "a sim at 20 frames/s: every frame is 20 Hz, not 30"
    assert "SLOW" in rate_line(lane)
    assert not rows[keys.PLANNER_CMD.key()]["slow"] and not rows[keys.SIM_TRUTH.key()]["slow"]
    info = rows[keys.CAMERA_INFO.key()]
    assert info["floor_hz"] == 0.67 and not info["slow"], "once every 30 frames, at whatever rate the frames come"


def test_timed_topics_have_a_floor_in_hz_and_events_have_none():
    rows = _rows({keys.PLANNER_STATE.key(): 0.5, keys.SIM_EPISODE.key(): 0.2})
    state = rows[keys.PLANNER_STATE.key()]
    assert state["floor_hz"] == 1.0 and state["slow"]
    assert rows[keys.SIM_EPISODE.key()]["floor_hz"] is None and not rows[keys.SIM_EPISODE.key()]["slow"]


def test_nothing_is_judged_before_a_whole_window_or_without_a_camera():
    early = _rows({keys.CAMERA_IMAGE.key(): 30.0, keys.LANE.key(): 5.0}, until=WINDOW_S / 2)
    assert not early[keys.LANE.key()]["slow"] and early[keys.LANE.key()]["floor_hz"] is None
    blind = _rows({keys.LANE.key(): 5.0})
    assert blind[keys.LANE.key()]["floor_hz"] is None, "no camera on the bus: a per-frame rate means nothing"
