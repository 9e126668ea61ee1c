"""DOLO latency with onnxruntime: preprocess, model, decode + NMS, per frame, p50 and p95.

    .venv/bin/python benchmarks/dolo_latency.py [--model models/dolo.onnx] [--images DIR] [--frames 500]
                                                 [--threads 1]

Frames are the sim's 640x480 camera images from a dataset split (default: the committed sample's), cycled;
each is read once before timing, so file decoding is not counted. The first 20 calls warm up and are not
counted. The target (issue 12): total p50 <= 10 ms with 1 intra-op thread on the 2-core dev machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from dolo.cli_model import image_paths  # noqa: E402
from dolo.infer.detector import Detector, read_rgb  # noqa: E402

WARMUP = 20
DEFAULT_IMAGES = REPO / "tests" / "data" / "dolo_sample" / "episodes"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(REPO / "models" / "dolo.onnx"))
    parser.add_argument("--images", default=str(DEFAULT_IMAGES), help="folder searched for images, recursively")
    parser.add_argument("--frames", type=int, default=500)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", default=None, help="also write the figures here (for `dolo card --latency`)")
    a = parser.parse_args(argv)
    try:
        paths = image_paths([a.images])[:200]
    except FileNotFoundError as err:
        print(err, file=sys.stderr)
        return 2
    frames = [read_rgb(p) for p in paths]
    detector = Detector(Path(a.model), threads=a.threads)
    stages = {"preprocess": [], "model": [], "decode+nms": [], "total": []}
    counts = []
    for i in range(WARMUP + a.frames):
        dets = detector.detect(frames[i % len(frames)])
        if i < WARMUP:
            continue
        t = detector.last_timings
        for name, value in zip(stages, (t.preprocess_ms, t.model_ms, t.postprocess_ms, t.total_ms)):
            stages[name].append(value)
        counts.append(len(dets))
    h, w = detector.input_hw
    print(f"model {a.model}: input {h}x{w}, {a.threads} intra-op thread(s), {a.frames} frames "
          f"({frames[0].shape[1]}x{frames[0].shape[0]} from {a.images}), {np.mean(counts):.1f} detections/frame")
    print(f"{'stage':<12} {'p50 ms':>8} {'p95 ms':>8} {'mean ms':>8}")
    for name, values in stages.items():
        v = np.asarray(values)
        print(f"{name:<12} {np.percentile(v, 50):8.2f} {np.percentile(v, 95):8.2f} {v.mean():8.2f}")
    p50 = float(np.percentile(stages["total"], 50))
    print(f"target total p50 <= 10 ms: {'met' if p50 <= 10.0 else 'MISSED'} ({p50:.2f} ms)")
    if a.json:
        figures = {name: {f"p{q}_ms": round(float(np.percentile(v, q)), 3) for q in (50, 95)}
                   for name, v in stages.items()}
        doc = {"threads": a.threads, "frames": a.frames, "input_hw": [h, w], "stages": figures,
               "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count()}
        Path(a.json).write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
