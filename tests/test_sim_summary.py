"""The sim's episode scorecard from ground truth alone (pure, no sim)."""

from __future__ import annotations

from services.sim.montage import caption
from services.sim.summary import EpisodeSummary, IntersectionLeft, Onset
from shared import schema
from shared.contract import FOLLOW_GAP


def truth(seq, gap, events=(), collision=False):
    pose = schema.Pose2D(x=0.0, y=0.0, theta=0.0)
    return schema.GroundTruth(seq=seq, stamp=seq / 30.0, follower=pose, leader=pose, leader_distance_m=gap,
                              leader_bearing_rad=0.0, leader_yaw_rad=0.0, leader_visible=True,
                              collision=collision, events=list(events))


def leave(robot, turn):
    return schema.IntersectionEvent(robot=robot, kind="leave", tile=[2, 0], turn=turn)


def test_turns_agreement_collisions_and_gap_band():
    s = EpisodeSummary(gap_target_m=0.45, gap_band_m=0.10, warmup_s=0.0)
    s.add(truth(0, 0.45, [leave("leader", "LEFT")]))
    events = s.add(truth(1, 0.50, [leave("follower", "LEFT")]))
    assert events == [IntersectionLeft(index=1, follower_turn="LEFT", leader_turn="LEFT", agreed=True, gap_m=0.50,
                                       stamp=1 / 30.0)]
    assert events[0].text() == "intersection 1 done: follower LEFT, leader LEFT (agreed), gap 0.50 m"
    s.add(truth(2, 0.80, [leave("leader", "RIGHT")], collision=True))
    s.add(truth(3, 0.40, [leave("follower", "STRAIGHT")], collision=True))  # one collision, two frames
    assert (s.intersections, s.turns_agreed, s.collisions, s.collision_frames) == (2, 1, 1, 2)
    assert s.gap_in_band == 0.75
    assert s.follower_caught_up
    d = s.as_dict()
    assert d["leader_turns"] == ["LEFT", "RIGHT"] and d["turns_agreed"] == 1
    assert "turns agreed 1/2" in s.text()


def test_each_collision_onset_names_what_was_hit_and_where():
    s = EpisodeSummary(warmup_s=0.0)
    hit = dict(collision=True)
    frames = [truth(0, 0.45), truth(1, 0.45, **hit), truth(2, 0.45, **hit), truth(3, 0.45), truth(4, 0.45, **hit)]
    frames[1].collision_with = frames[2].collision_with = "barrier at (1.60, -3.07)"
    frames[1].tile = frames[2].tile = [2, 5]
    frames[4].collision_with, frames[4].tile = "leader", [3, 5]
    events = [event for f in frames for event in s.add(f)]
    assert [(e.kind, e.index, e.what, e.tile) for e in events] == [
        ("collision", 1, "barrier at (1.60, -3.07)", (2, 5)), ("collision", 2, "leader", (3, 5))]
    assert [e.text() for e in events] == [
        "COLLISION 1: follower touches barrier at (1.60, -3.07) on tile (2, 5) at t 0.0 s",
        "COLLISION 2: follower touches leader on tile (3, 5) at t 0.1 s"]
    assert s.as_dict()["collided_with"] == ["t 0.0 s, tile (2, 5): barrier at (1.60, -3.07)",
                                            "t 0.1 s, tile (3, 5): leader"]


def test_each_off_road_onset_is_a_progress_line_with_its_tile():
    s = EpisodeSummary(warmup_s=0.0)
    frames = [truth(0, 0.45), truth(30, 0.45), truth(31, 0.45), truth(60, 0.45)]
    frames[1].off_road = frames[2].off_road = True
    frames[1].tile = frames[2].tile = [4, 1]
    events = [event for f in frames for event in s.add(f)]
    assert events == [Onset("off_road", index=1, tile=(4, 1), stamp=1.0)]
    assert events[0].text() == "OFF ROAD 1: follower left the road on tile (4, 1) at t 1.0 s"
    assert s.off_road == 1


def test_a_turn_the_follower_did_not_know_disagrees_and_prints_as_a_question_mark():
    s = EpisodeSummary(warmup_s=0.0)
    s.add(truth(0, 0.45, [leave("leader", "RIGHT")]))
    (event,) = s.add(truth(1, 0.45, [leave("follower", "")]))
    assert (event.follower_turn, event.agreed) == ("?", False)
    assert event.text() == "intersection 1 done: follower ?, leader RIGHT (DISAGREED), gap 0.45 m"
    assert caption(event, truth(1, 0.45)) == "#1 ?  t 0 s  gap 0.45 m"


def test_montage_captions_come_from_the_events():
    at = truth(95, 0.512)
    assert caption(None, at) == "start  t 3 s  gap 0.51 m"
    left = IntersectionLeft(index=3, follower_turn="LEFT", leader_turn="LEFT", agreed=True, gap_m=0.512, stamp=at.stamp)
    assert caption(left, at) == "#3 LEFT  t 3 s  gap 0.51 m"
    assert caption(Onset("collision", 2, (3, 5), at.stamp, what="leader"), at) == "COLLISION 2  t 3 s  gap 0.51 m"
    assert caption(Onset("off_road", 1, None, at.stamp), at) == "OFF ROAD 1  t 3 s  gap 0.51 m"


def test_the_summary_scores_against_the_contracts_gap():
    s = EpisodeSummary(warmup_s=0.0)
    assert (s.gap_target_m, s.gap_band_m) == (FOLLOW_GAP.target_m, FOLLOW_GAP.band_m)
    for seq, gap in enumerate((0.45, 0.40, 0.54, 0.30, 0.60)):
        s.add(truth(seq, gap))
    assert s.gap_in_band_frames == 3
    assert "gap in band (0.45 +/- 0.10 m) 60%" in s.text()
