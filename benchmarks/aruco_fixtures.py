"""Pick a handful of real sim frames for the ArUco tests: tests/data/aruco/.

    .venv/bin/python -m benchmarks.aruco_fixtures runs/aruco/*.dfrec -o tests/data/aruco

From recordings with ground truth it keeps one frame nearest each wanted
(distance, |yaw|) and one frame where the leader's marker is out of view, as
JPEG (quality 95, so the set stays well under 1 MB) with the frame's
CameraInfo and GroundTruth, exactly as the sim sent them, in ``frames.json``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import cv2
import msgspec

from shared.images import to_bgr
from shared.recording import frames_with_truth

# (name, distance m, |yaw| deg): near and far, leader straight ahead and turning.
WANTED = [
    ("near_straight", 0.30, 0.0),
    ("near_turning", 0.35, 35.0),
    ("mid_straight", 0.55, 5.0),
    ("mid_turning", 0.60, 30.0),
    ("far_straight", 0.90, 5.0),
]
JPEG_QUALITY = 95


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("recordings", nargs="+", type=Path)
    parser.add_argument("-o", "--out", type=Path, default=Path("tests/data/aruco"))
    args = parser.parse_args(argv)

    best: dict[str, tuple[float, object]] = {}
    for path in args.recordings:
        for frame in frames_with_truth(path):
            truth = frame.truth
            if truth is None or frame.info is None:
                continue
            if not truth.leader_visible and not truth.marker_visible:
                score = 0.0 if "no_marker" not in best else math.inf  # the first one will do
                if score < best.get("no_marker", (math.inf,))[0]:
                    best["no_marker"] = (score, frame)
                continue
            if not truth.marker_visible:
                continue
            for name, distance, yaw_deg in WANTED:
                score = abs(truth.leader_distance_m - distance) / 0.05 + abs(
                    abs(math.degrees(truth.leader_yaw_rad)) - yaw_deg) / 5.0
                if score < best.get(name, (math.inf,))[0]:
                    best[name] = (score, frame)

    args.out.mkdir(parents=True, exist_ok=True)
    index = []
    for name, (_, frame) in sorted(best.items()):
        file = f"{name}.jpg"
        cv2.imwrite(str(args.out / file), to_bgr(frame.image), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        index.append({"name": name, "file": file,
                      "info": json.loads(msgspec.json.encode(frame.info)),
                      "truth": json.loads(msgspec.json.encode(frame.truth))})
        t = frame.truth
        print(f"{name}: seq {frame.image.seq} d {t.leader_distance_m:.3f} m bearing "
              f"{math.degrees(t.leader_bearing_rad):.1f} yaw {math.degrees(t.leader_yaw_rad):.1f} deg")
    (args.out / "frames.json").write_text(json.dumps(index, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
