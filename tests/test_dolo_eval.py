"""The evaluation's arithmetic: pycocotools' mAP on known cases, the greedy IoU matching, the bins' P and R."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dolo.evaluate import coco
from dolo.evaluate.groundtruth import ImageTruth
from dolo.evaluate.matching import MatchTally, box_iou, macro_pr, match_image
from dolo.infer.schema import Detection

NAMES = ("duckiebot", "duckie")


def _truth(image_id: int, boxes: list, classes: list, dist_bins=None, rot_bins=None) -> ImageTruth:
    """Boxes in pixels of a 640x480 image -> an ImageTruth (rows normalised to the image)."""
    rows = []
    for i, ((x0, y0, x1, y1), c) in enumerate(zip(boxes, classes)):
        db = dist_bins[i] if dist_bins else 2
        rb = rot_bins[i] if rot_bins else 2
        rows.append([c, (x0 + x1) / 2 / 640, (y0 + y1) / 2 / 480, (x1 - x0) / 640, (y1 - y0) / 480, db, rb,
                     0.5, 0.0, 0.1])
    return ImageTruth(image_id, None, "m", 640, 480, np.array(rows, float).reshape(-1, 10))


def _det(box, c=0, score=0.9, dist_bin=2, rot_bin=2, metres=0.5, yaw=0.1) -> Detection:
    probs = [0.0] * 5
    return Detection(class_name=NAMES[c], class_id=c, score=score, box=list(box), distance_m=metres, bearing_rad=0.0,
                     yaw_rad=yaw, distance_bin=dist_bin, rotation_bin=rot_bin, distance_probs=probs,
                     rotation_probs=probs)


TRUTHS = [_truth(0, [(10, 10, 110, 90), (300, 200, 360, 260)], [0, 1]), _truth(1, [(400, 100, 500, 200)], [0])]


def test_perfect_detections_score_one():
    dets = {t.image_id: [_det(b, c) for b, c in zip(t.boxes, t.classes)] for t in TRUTHS}
    result = coco.coco_map(TRUTHS, dets, NAMES)
    assert result["map50"] == pytest.approx(1.0) and result["map50_95"] == pytest.approx(1.0)
    tally = MatchTally()
    for t in TRUTHS:
        tally.add(t, dets[t.image_id])
    report = tally.report()
    assert report["class"] == {"precision": 1.0, "recall": 1.0}
    assert report["distance_error_m"]["within_1m"]["median"] == pytest.approx(0.0)


def test_a_missed_box_and_a_wrong_class_lower_map_and_recall():
    dets = {0: [_det(TRUTHS[0].boxes[0], 0), _det(TRUTHS[0].boxes[1], 0)], 1: []}  # duckie called a duckiebot
    result = coco.coco_map(TRUTHS, dets, NAMES)
    assert result["per_class"]["duckie"]["map50"] == pytest.approx(0.0)
    assert 0.0 < result["map50"] < 1.0
    tally = MatchTally()
    for t in TRUTHS:
        tally.add(t, dets[t.image_id])
    assert tally.report()["class"] == {"precision": 0.5, "recall": pytest.approx(1 / 3, abs=1e-4)}


def test_no_detections_at_all_is_zero_not_an_error():
    assert coco.coco_map(TRUTHS, {}, NAMES)["map50"] == 0.0


def test_greedy_matching_takes_the_best_score_first_and_each_truth_once():
    truth = _truth(0, [(0, 0, 100, 100)], [0])
    dets = [_det((5, 5, 105, 105), score=0.5), _det((0, 0, 100, 100), score=0.9), _det((0, 0, 100, 100), c=1)]
    assert match_image(truth, dets) == [(1, 0)]
    assert match_image(truth, [_det((60, 0, 160, 100))]) == []  # IoU 0.25 < 0.5


def test_box_iou():
    assert box_iou([[0, 0, 10, 10]], [[5, 0, 15, 10]])[0, 0] == pytest.approx(1 / 3)


def test_macro_pr_over_the_bins_present():
    confusion = np.zeros((5, 5), int)
    confusion[0, 0], confusion[0, 1], confusion[1, 1] = 3, 1, 4
    precision, recall = macro_pr(confusion)
    assert precision == pytest.approx((1.0 + 0.8) / 2) and recall == pytest.approx((0.75 + 1.0) / 2)
    assert all(math.isnan(x) for x in macro_pr(np.zeros((5, 5), int)))


def test_bins_and_angles_are_tallied_from_matched_pairs():
    truth = _truth(0, [(0, 0, 100, 100), (200, 0, 300, 100)], [0, 0], dist_bins=[1, 3], rot_bins=[0, 4])
    dets = [_det((0, 0, 100, 100), dist_bin=1, rot_bin=1, yaw=0.1 + math.radians(20)),
            _det((200, 0, 300, 100), dist_bin=3, rot_bin=4, metres=0.7)]
    tally = MatchTally()
    tally.add(truth, dets)
    report = tally.report()
    assert report["distance_bin"]["precision"] == 1.0 and report["distance_bin"]["recall"] == 1.0
    assert report["rotation_bin"]["recall"] == 0.5
    assert report["yaw_error_deg"]["n"] == 2 and report["yaw_error_deg"]["p90"] == pytest.approx(18.0, abs=0.01)
    assert report["distance_error_m"]["all"]["median"] == pytest.approx(0.1)
    # read off the continuous heads: 0.5 m is medium (bin 2, not the true 1) and 0.7 m is far (bin 3, right)
    assert report["bins_from_continuous"]["distance"] == {"precision": 0.5, "recall": 0.5}


def test_a_ranged_tally_keeps_only_the_near_pairs():
    truth = _truth(0, [(0, 0, 100, 100), (200, 0, 300, 100)], [0, 0], rot_bins=[0, 4])
    truth.rows[1, 7] = 1.5  # the second object is 1.5 m away
    dets = [_det((0, 0, 100, 100), rot_bin=0), _det((200, 0, 300, 100), rot_bin=2)]
    near = MatchTally(max_distance_m=1.0)
    near.add(truth, dets)
    report = near.report()
    assert report["rotation_bin"]["precision"] == 1.0 and report["rotation_bin"]["recall"] == 1.0
    assert report["yaw_error_deg"]["n"] == 1
