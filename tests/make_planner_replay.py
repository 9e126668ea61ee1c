"""Write the planner's replay fixture: scripted-world inputs and the commands the core answers them with.

    .venv/bin/python -m tests.make_planner_replay [--out-dir tests/data]

The scenario (tests/planner_scenario.py): a leader at 0.2 m/s, the follower
0.45 m behind, a LEFT then a RIGHT intersection, one ArUco-like tracker with
noise. The planner core drives the follower in the loop while recording, so
the inputs are what a follower under this planner would see. Two files:
``planner_replay_inputs.msgpack`` (LaneEstimate and Target records, in the
order the node must get them: a frame's targets, then its lane estimate) and
``planner_replay_expected.msgpack`` (the Command and PlannerState per frame).
Both use shared.recording's format, so `duckiefollow tap`-style tools read them.
The camera's place on the robot is the scenario's (the sim's: 0.066 m ahead of
the axle); it travels as CameraInfo, which the replay test publishes before the
inputs. Rerun after a deliberate change of the planner's behaviour, and say so
in the commit.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from services.planner import params as planner_params
from services.planner.core import Planner
from shared import keys, schema
from shared.recording import RecordingWriter
from tests import planner_scenario as sc

PIECES = [("straight", 0.9), ("intersection", "LEFT"), ("straight", 0.9), ("intersection", "RIGHT"),
          ("straight", 0.6)]
SECONDS = 17.0
POLICY = "prefer=aruco"


def generate(out_dir: Path) -> tuple[Path, Path]:
    world = sc.World(sc.build_road(PIECES), seed=7, trackers=("aruco",))
    planner = Planner(planner_params.load(), POLICY, camera_forward_m=sc.CAMERA_FORWARD)
    inputs_path = out_dir / "planner_replay_inputs.msgpack"
    expected_path = out_dir / "planner_replay_expected.msgpack"
    meta = {"scenario": "LEFT then RIGHT at 0.2 m/s", "policy": POLICY, "pieces": [list(p) for p in PIECES]}
    with RecordingWriter(inputs_path, meta) as inputs, RecordingWriter(expected_path, meta) as expected:
        for _ in range(int(SECONDS * 30)):
            frame = world.observe()
            for name, target in frame.targets:
                inputs.write(keys.TRACKER_TARGET.key(tracker=name), schema.encode(target), t=target.stamp)
            inputs.write(keys.LANE.key(), schema.encode(frame.lane), t=frame.lane.stamp)
            cmd, state = planner.step(frame.lane, frame.targets)
            expected.write(keys.PLANNER_CMD.key(), schema.encode(cmd), t=cmd.stamp)
            expected.write(keys.PLANNER_STATE.key(), schema.encode(state), t=state.stamp)
            world.apply(cmd)
    print(f"{inputs_path}: {world.seq} frames; turns {planner.crossing.turns}; collided {world.collided}")
    return inputs_path, expected_path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out-dir", default=str(Path(__file__).resolve().parent / "data"))
    args = parser.parse_args(argv)
    generate(Path(args.out_dir))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
