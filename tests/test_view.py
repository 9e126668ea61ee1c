import numpy as np

from shared import schema
from tools.frames_draw import FrameJoin, contact_sheet, render


def _frame_messages(seq):
    image = schema.Image(seq=seq, width=64, height=48, data=np.full((48, 64, 3), 90, np.uint8).tobytes())
    lane = schema.LaneEstimate(seq=seq, valid=True, lateral_offset_m=0.01, stop_line_distance_m=0.2)
    target = schema.Target(seq=seq, tracker="aruco", found=True, distance_m=0.5,
                           corners=[[10, 10], [20, 10], [20, 20], [10, 20]])
    command = schema.Command(seq=seq, linear_mps=0.2, angular_radps=0.1)
    return image, lane, target, command


def test_a_frame_is_complete_when_the_planner_answered_it():
    join = FrameJoin()
    image, lane, target, command = _frame_messages(5)
    assert join.add(schema.PlannerState(state="FOLLOWING")) is None
    for msg in (image, lane, target):
        assert join.add(msg) is None
    entry = join.add(command)
    assert entry["Image"] is image and entry["LaneEstimate"] is lane and entry["targets"]["aruco"] is target
    assert 5 not in join.frames


def test_a_command_for_a_frame_never_seen_completes_nothing():
    join = FrameJoin(keep=4)
    assert join.add(schema.Command(seq=9, linear_mps=0, angular_radps=0)) is None
    for seq in range(10, 20):
        join.add(_frame_messages(seq)[0])
    assert len(join.frames) == 4, "old frames are forgotten"


def test_render_draws_the_marker_and_a_text_panel_below_the_frame():
    join = FrameJoin()
    for msg in _frame_messages(3)[:3]:
        join.add(msg)
    entry = join.add(_frame_messages(3)[3])
    picture = render(entry, schema.PlannerState(state="STOPPED", reason="leader_too_close"))
    assert picture.shape == (48 + 88, 64, 3)
    assert (picture[10, 15] != 90).any(), "the marker outline is drawn"
    assert picture[48:].any(), "the panel has text"
    sheet = contact_sheet([picture] * 4)
    assert sheet.shape[1] == 3 * int(64 * 0.75)


def test_render_draws_a_detectors_leader_box_and_the_duckies_it_saw():
    join = FrameJoin()
    image, lane, _, command = _frame_messages(4)
    box = schema.Box(x0=30, y0=5, x1=60, y1=40, label="duckiebot")
    dolo = schema.Target(seq=4, tracker="dolo", found=True, distance_m=0.5, box=box)
    duckie = schema.Sighting(label="duckie", score=0.8, box=schema.Box(x0=2, y0=30, x1=12, y1=44), distance_m=0.3,
                             bearing_rad=0.2, x_m=0.3, y_m=0.06)
    leader = schema.Sighting(label="duckiebot", score=0.9, box=box, distance_m=0.6, bearing_rad=0.0, x_m=0.6, y_m=0.0,
                             is_leader=True)
    for msg in (image, lane, dolo, schema.Sightings(seq=4, tracker="dolo", objects=[duckie, leader])):
        join.add(msg)
    entry = join.add(command)
    assert entry["sightings"]["dolo"].objects[0] is duckie
    picture = render(entry, None)
    assert (picture[20, 30] != 90).any(), "the leader's box is drawn"
    assert (picture[37, 2] != 90).any(), "the duckie's box is drawn"
