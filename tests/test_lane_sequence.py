"""The lane detector over real drives through bends, with and without its marking memory.

tests/data/lane_sequence (tests/make_lane_sequence_fixture.py): every other frame of the real sim's
autopilot driving udem1's first left bend (frames 70-200 of benchmarks/capture_lane_sequences.py's
udem1), with the truth and the commands between frames. tests/data/lane_sequence_bend_entry: the same of
a closed-loop follower entering a sharp right bend (the realistic suite's TTIC_ripltown seed 11, frames
1650-1730, rendered again by benchmarks/capture_episode_frames.py). The
detector is fed them in order with the motion dead-reckoned from those commands, as the lane node does
with the planner's.
"""

import json
import math
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from services.lane.detector import DEFAULTS, LaneDetector
from shared.camera import Camera
from shared.contract import FOLLOWER_RESPONSE
from shared.ego_motion import camera_motion
from shared.odometry import Actuator, Odometry, Pose
from shared.params import load_params

DATA = Path(__file__).parent / "data" / "lane_sequence"
DEFAULTS_LANE = load_params(DEFAULTS)["lane"]


def drive(memory: bool, data: Path = DATA, sets: tuple[str, ...] = ()) -> list[tuple[dict, object]]:
    meta = json.loads((data / "meta.json").read_text())
    camera = Camera.from_info(SimpleNamespace(**meta["camera"]))
    detector = LaneDetector(load_params(DEFAULTS, sets=[f"memory.enabled={str(memory).lower()}", *sets]))
    r = FOLLOWER_RESPONSE  # the robot's response to a command, as the lane node's dead reckoning has it
    odometry, motion, out = Odometry(Actuator(r.delay_s, r.tau_v_s, r.tau_w_s)), None, []
    for line in (data / "frames.jsonl").read_text().splitlines():
        row = json.loads(line)
        frame = np.zeros((row["height"], row["width"], 3), np.uint8)  # the rows above the crop are not stored
        frame[row["crop_row"]:] = cv2.imread(str(data / row["file"]))
        out.append((row, detector.detect(frame, camera, motion).pose))
        # The commands between this kept frame and the next move the robot to where the next is seen.
        p = odometry.pose
        before = Pose(p.x, p.y, p.theta)
        for linear, angular, dt in row["commands"]:
            odometry.advance(linear, angular, dt)
        motion = camera_motion(before, odometry.pose, camera_forward_m=0.0,  # the axle's motion
                               dt=sum(dt for _, _, dt in row["commands"]))
    return out


def curve_errors(results) -> tuple[float, np.ndarray]:
    """On the curve tiles: the share of frames with an estimate, and (lateral m, heading deg) errors."""
    curve = [(row, pose) for row, pose in results if row["tile_kind"].startswith("curve")]
    errors = np.array([(abs(p.lateral_m - r["lane_offset_m"]),
                        abs(math.degrees(math.remainder(p.heading_rad - r["lane_heading_rad"], math.tau))))
                       for r, p in curve if p.valid]).reshape(-1, 2)
    return len(errors) / len(curve), errors


@pytest.fixture(scope="module")
def with_memory():
    return drive(memory=True)


def test_the_memory_gives_curves_an_estimate_and_the_right_heading(with_memory):
    share, errors = curve_errors(with_memory)
    # Measured: 7.3 deg and 1.3 cm median (fit.retry_starts on: 5.8 deg; each frame alone: 17.0 deg, 3.7 cm).
    # A few of the bend's first frames are fitted alone, where the memory left the arc ahead unexplained.
    assert share >= 0.85, f"estimates on {share:.0%} of the curve frames"
    assert np.median(errors[:, 1]) <= 9.0, f"median heading error {np.median(errors[:, 1]):.1f} deg on curves"
    assert np.median(errors[:, 0]) <= 0.02, f"median lateral error {100 * np.median(errors[:, 0]):.1f} cm"


def test_without_the_memory_the_same_bends_are_read_badly(with_memory):
    """The fixture is a hard case: each frame alone sees the bend ahead and misreads where on it we are."""
    _, errors = curve_errors(drive(memory=False))
    assert np.median(errors[:, 1]) > 10.0
    assert np.median(errors[:, 1]) > np.median(curve_errors(with_memory)[1][:, 1]) + 5.0


def test_remembered_points_are_used_and_frames_without_motion_fit_alone(with_memory):
    assert with_memory[0][1].remembered_points == 0  # nothing heard yet: the first frame is alone
    # Most frames fit with the memory; the rest alone, where it left the yellow dashes seen then unexplained.
    assert sum(pose.remembered_points > 0 for _, pose in with_memory) >= 0.8 * len(with_memory)


BEND_ENTRY = Path(__file__).parent / "data" / "lane_sequence_bend_entry"


def test_from_the_maps_bends_a_sharp_bend_entered_in_the_closed_loop_keeps_an_estimate():
    # The closed loop's worst case on curves: entering a sharp right bend, the bend begins ahead of the foot
    # point, and the fit with one change of curvature at the robot explained neither the straight behind nor
    # the arc ahead. Measured: 100 % of the curve frames with an estimate, 4.7 deg median heading error, 1.1 cm
    # (fit.retry_starts off: 54 %, the rest "wrong_way").
    retried = drive(memory=True, data=BEND_ENTRY, sets=("fit.retry_starts.enabled=true",))
    share, errors = curve_errors(retried)
    assert share >= 0.9, f"estimates on {share:.0%} of the curve frames"
    assert np.median(errors[:, 1]) <= 6.0, f"median heading error {np.median(errors[:, 1]):.1f} deg on curves"
    assert np.median(errors[:, 0]) <= 0.02, f"median lateral error {100 * np.median(errors[:, 0]):.1f} cm"
    plain, _ = curve_errors(drive(memory=True, data=BEND_ENTRY, sets=("fit.retry_starts.enabled=false",)))
    assert plain <= 0.7, f"without the bends' starts {plain:.0%} of the curve frames had an estimate"
    # The estimates carry the bend for the planner's feed-forward: the map's right bend at the foot point or
    # past a change ahead on half the curve frames (measured 14 of 28; the bend's last part is fitted by the
    # default fit, nearly straight), and never a left one.
    right = -1.0 / DEFAULTS_LANE["right_centre_radius_m"]
    curve = [p for row, p in retried if row["tile_kind"].startswith("curve") and p.valid]
    told = [p for p in curve if min(abs(p.curvature - right), abs(p.curvature_ahead - right)) < 0.01]
    assert len(told) >= 0.4 * len(curve), f"the bend's curvature in {len(told)} of {len(curve)} curve estimates"
    assert max(max(p.curvature, p.curvature_ahead) for _, p in retried if p.valid) < 0.5, "a left bend read"
