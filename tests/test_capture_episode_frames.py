"""benchmarks/capture_episode_frames.py: a recorded episode's camera rendered again at its truth poses.

The episode is made here: the real sim (its own environment) gives an on-road start pose on udem1, a
recording carries three frames of truth along that lane (the follower 3 cm further each frame, its lane
offset and heading as the truth says) and a command each; the script renders them in the real sim. The lane
detector then reads each rendered frame where the truth put the robot, which a frame rendered anywhere else
would not give.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path
from types import SimpleNamespace

import cv2
import pytest

from services.lane.detector import DEFAULTS, LaneDetector
from shared import keys, schema
from shared.camera import Camera
from shared.params import load_params
from shared.recording import RecordingWriter
from tests.procs import SIM_PYTHON
from tools.eval import episode as episode_mod

REPO = Path(__file__).resolve().parent.parent
ENV = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"}
START = """
import json
from services.sim.world import EpisodeConfig, World, WorldConfig
world = World(WorldConfig(), EpisodeConfig(map_name="udem1", seed=0, route=""))
t = world.truth(seq=0)
print(json.dumps(dict(follower=[t.follower.x, t.follower.y, t.follower.theta],
                      leader=[t.leader.x, t.leader.y, t.leader.theta], tile=t.tile, kind=t.tile_kind,
                      offset=t.lane_offset_m, heading=t.lane_heading_rad)))
"""


@pytest.fixture(scope="module")
def start() -> dict:
    proc = subprocess.run([SIM_PYTHON, "-c", START], cwd=REPO, capture_output=True, text=True, timeout=180, env=ENV)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _episode(folder: Path, start: dict, lateral_m: float) -> None:
    """Three frames along the start's lane, the follower ``lateral_m`` left of where the sim started it."""
    x, y, theta = start["follower"]
    left = (-math.sin(theta), math.cos(theta))
    folder.mkdir(parents=True)
    with RecordingWriter(folder / episode_mod.RECORDING) as rec:
        for seq in range(3):
            along = 0.03 * seq
            pose = schema.Pose2D(x=x + along * math.cos(theta) + lateral_m * left[0],
                                 y=y + along * math.sin(theta) + lateral_m * left[1], theta=theta)
            lead = schema.Pose2D(x=start["leader"][0], y=start["leader"][1], theta=start["leader"][2])
            truth = schema.GroundTruth(seq=seq, stamp=seq / 30.0, wall_time=100.0 + seq / 30.0, follower=pose,
                                       leader=lead, leader_distance_m=0.5, leader_bearing_rad=0.0,
                                       leader_yaw_rad=0.0, leader_visible=True, marker_visible=True,
                                       lane_offset_m=start["offset"] + lateral_m, lane_heading_rad=start["heading"],
                                       tile=start["tile"], tile_kind=start["kind"])
            command = schema.Command(seq=seq, stamp=seq / 30.0, wall_time=100.01 + seq / 30.0, linear_mps=0.9,
                                     angular_radps=0.0, source="planner")
            for msg in (truth, command):
                topic = next(t for t in keys.TOPICS if isinstance(msg, t.type))
                rec.write(topic.key(), schema.encode(msg), t=msg.wall_time)
    (folder / episode_mod.SPEC).write_text(json.dumps({"id": folder.name, "map": "udem1", "seed": 0, "route": ""}))


def test_the_recorded_path_is_rendered_where_the_truth_puts_the_robot(tmp_path, start):
    episode = tmp_path / "runs" / "udem1_s0"
    _episode(episode, start, lateral_m=0.04)
    out = tmp_path / "frames"
    proc = subprocess.run([SIM_PYTHON, str(REPO / "benchmarks" / "capture_episode_frames.py"), str(episode),
                           "--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=300, env=ENV)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [json.loads(line) for line in (out / "udem1_s0" / "frames.jsonl").read_text().splitlines()]
    assert [r["file"] for r in rows] == ["00000.jpg", "00001.jpg", "00002.jpg"]
    assert rows[0]["linear_mps"] == pytest.approx(0.9) and rows[0]["dt"] == pytest.approx(1 / 30.0)
    camera = Camera.from_info(SimpleNamespace(**rows[0]["camera"]))
    for row in rows:
        pose = LaneDetector(load_params(DEFAULTS)).detect(cv2.imread(str(out / "udem1_s0" / row["file"])), camera).pose
        assert pose.valid, f"{row['file']}: {pose.status}"
        # 4 cm left of the lane centre, as recorded: a frame rendered at the sim's own start would read ~0.
        assert pose.lateral_m == pytest.approx(row["lane_offset_m"], abs=0.015)
        assert pose.heading_rad == pytest.approx(row["lane_heading_rad"], abs=math.radians(3))


def test_a_folder_that_is_not_an_episode_is_refused_in_one_line(tmp_path):
    proc = subprocess.run([SIM_PYTHON, str(REPO / "benchmarks" / "capture_episode_frames.py"), str(tmp_path),
                           "--out", str(tmp_path / "frames")], cwd=REPO, capture_output=True, text=True,
                          timeout=120, env=ENV)
    assert proc.returncode == 2
    assert "no episode.json" in proc.stderr and str(tmp_path) in proc.stderr
