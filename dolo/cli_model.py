"""`duckiefollow dolo export | eval | detect | table3`: from a trained checkpoint to numbers and detections.

    duckiefollow dolo export --checkpoint runs/dolo_train/NAME/last.pt -o models/dolo.onnx
    duckiefollow dolo eval --model models/dolo.onnx --data runs/dolo_full -o runs/dolo_eval/NAME
    duckiefollow dolo detect --model models/dolo.onnx frame.jpg frames/ -o preds.json [--draw DIR]
    duckiefollow dolo table3 --row "ours=runs/dolo_eval/NAME" ... -o docs/dolo_table3.md
    duckiefollow dolo card --model models/dolo.onnx --eval NAME=runs/dolo_eval/NAME ... -o models/dolo.json

export needs the train extra (torch, onnx); eval and detect run on onnxruntime alone.
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path
from typing import Callable, Sequence

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")
SHIPPED_MODEL = Path(__file__).resolve().parents[1] / "models" / "dolo.onnx"  # found from any working directory


def handle_errors(prog: str, on_interrupt: Callable[[argparse.Namespace], str] | None = None) -> Callable:
    """Runs a subcommand: a known problem is one line naming it (exit 2), Ctrl-C is exit 130 (with
    ``on_interrupt(args)``'s advice, if given)."""

    def wrap(fn: Callable[[argparse.Namespace], int]) -> Callable:
        @functools.wraps(fn)
        def run(args: argparse.Namespace) -> int:
            from dolo.infer.metadata import ModelError

            known: tuple = (ModelError, FileNotFoundError, ValueError)
            try:
                from dolo.train.trainer import TrainError

                known += (TrainError,)
            except ImportError:  # torch is not installed: eval and detect do not need it
                pass
            try:
                return fn(args)
            except known as err:
                print(f"{prog}: {err}", file=sys.stderr)
                return 2
            except KeyboardInterrupt:
                advice = f"; {on_interrupt(args)}" if on_interrupt else ""
                print(f"\n{prog}: interrupted{advice}", file=sys.stderr)
                return 130

        return run

    return wrap


@handle_errors("duckiefollow dolo export")
def _export(a: argparse.Namespace) -> int:
    from dolo.train.export import export_checkpoint

    doc = export_checkpoint(Path(a.checkpoint), Path(a.output), opset=a.opset)
    size_mb = Path(a.output).stat().st_size / 1e6
    print(f"{a.output}: {size_mb:.1f} MB, input {doc['input_hw'][0]}x{doc['input_hw'][1]}, {doc['ordinal']} heads, "
          f"trained {doc['training']['epoch']} epochs in {doc['training']['seconds'] / 60:.1f} min")
    return 0


def export(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="duckiefollow dolo export",
                                     description="a training checkpoint (EMA weights) to ONNX with DOLO metadata")
    parser.add_argument("--checkpoint", required=True, help="OUT/last.pt of `dolo train`")
    parser.add_argument("-o", "--output", required=True, help="the .onnx to write")
    parser.add_argument("--opset", type=int, default=17)
    return _export(parser.parse_args(argv))


@handle_errors("duckiefollow dolo eval")
def _eval(a: argparse.Namespace) -> int:
    from dolo.evaluate.run import evaluate_model

    doc = evaluate_model(Path(a.model), Path(a.data), Path(a.output), splits=a.splits.split(","),
                         threads=a.threads, progress=not a.no_progress)
    for split, row in doc["splits"].items():
        print(f"{split}: mAP@0.5 {row['map50']:.3f}  mAP@0.5:0.95 {row['map50_95']:.3f}  "
              f"dist P/R {row['distance_bin']['precision']}/{row['distance_bin']['recall']}  "
              f"rot P/R {row['rotation_bin']['precision']}/{row['rotation_bin']['recall']}  "
              f"dist err<=1m {row['distance_error_m']['within_1m']['median']} m  "
              f"yaw err {row['yaw_error_deg']['median']} deg")
    print(f"{a.output}: eval.json, report.md and plots written")
    return 0


def evaluate(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="duckiefollow dolo eval",
                                     description="score an exported model on dataset splits (Table III's metrics)")
    parser.add_argument("--model", required=True, help="an exported .onnx")
    parser.add_argument("--data", required=True, help="dataset folder (with yolo/<split>)")
    parser.add_argument("-o", "--output", required=True, help="folder for eval.json, report.md and the plots")
    parser.add_argument("--splits", default="test,test_map", help="comma-separated (default %(default)s)")
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime intra-op threads")
    parser.add_argument("--no-progress", action="store_true")
    return _eval(parser.parse_args(argv))


def image_paths(inputs: Sequence[str]) -> list[Path]:
    """Files as given, folders expanded to their images (recursively, sorted); a missing path is an error."""
    out: list[Path] = []
    for text in inputs:
        path = Path(text)
        if path.is_dir():
            found = sorted(p for p in path.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise FileNotFoundError(f"folder {path} has no images ({', '.join(IMAGE_SUFFIXES)})")
            out += found
        elif path.is_file():
            out.append(path)
        else:
            raise FileNotFoundError(f"no image or folder {path}")
    return out


@handle_errors("duckiefollow dolo detect")
def _detect(a: argparse.Namespace) -> int:
    import cv2
    import msgspec
    from tqdm import tqdm

    from dolo.infer import schema
    from dolo.infer.detector import Detector, read_rgb
    from dolo.infer.draw import draw_detections, montage

    detector = Detector(Path(a.model), threads=a.threads, conf_threshold=a.conf, iou_threshold=a.iou)
    paths = image_paths(a.inputs)
    draw_dir = Path(a.draw) if a.draw else None
    if draw_dir:
        draw_dir.mkdir(parents=True, exist_ok=True)
    images, errors, drawn_frames = [], [], []
    for path in tqdm(paths, desc="detect", unit="img", disable=a.no_progress or len(paths) < 2):
        try:
            image = read_rgb(path)
        except FileNotFoundError as err:  # one bad file is reported, the rest still run
            errors.append(schema.ImageError(image=str(path), error=str(err)))
            continue
        dets = detector.detect(image)
        images.append(schema.ImageResult(image=str(path), width=image.shape[1], height=image.shape[0],
                                         detections=dets))
        if draw_dir or (a.montage and len(drawn_frames) < a.montage_frames):
            drawn = draw_detections(image, dets)
            if draw_dir:
                cv2.imwrite(str(draw_dir / f"{len(images) - 1:05d}_{path.stem}.jpg"),
                            cv2.cvtColor(drawn, cv2.COLOR_RGB2BGR))
            if a.montage and len(drawn_frames) < a.montage_frames:
                drawn_frames.append(drawn)
    doc = schema.Predictions(model=str(a.model), format=detector.meta["format"], input_hw=list(detector.input_hw),
                             conf_threshold=a.conf, iou_threshold=a.iou, images=images, errors=errors)
    out = Path(a.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(msgspec.json.format(msgspec.json.encode(doc), indent=1) + b"\n")
    if a.montage and drawn_frames:
        Path(a.montage).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(a.montage), cv2.cvtColor(montage(drawn_frames), cv2.COLOR_RGB2BGR))
    total = sum(len(r.detections) for r in images)
    print(f"{out}: {total} detections in {len(images)} images" + (f"; {len(errors)} unreadable" if errors else ""))
    for e in errors:
        print(f"  {e.image}: {e.error}", file=sys.stderr)
    return 1 if errors and not images else 0


def detect(argv: Sequence[str]) -> int:
    from dolo.infer.detector import CONF_THRESHOLD, IOU_THRESHOLD

    parser = argparse.ArgumentParser(prog="duckiefollow dolo detect",
                                     description="run an exported DOLO model on images (onnxruntime only)")
    parser.add_argument("inputs", nargs="+", metavar="IMAGE_OR_DIR")
    parser.add_argument("--model", default=str(SHIPPED_MODEL), help="default: the shipped models/dolo.onnx")
    parser.add_argument("-o", "--output", required=True, help="predictions JSON (docs/dolo.md has its schema)")
    parser.add_argument("--conf", type=float, default=CONF_THRESHOLD, help="score threshold (default %(default)s)")
    parser.add_argument("--iou", type=float, default=IOU_THRESHOLD, help="NMS IoU (default %(default)s)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--draw", default=None, help="also write each image with its detections drawn here")
    parser.add_argument("--montage", default=None, help="also write the first frames, drawn, as one grid image")
    parser.add_argument("--montage-frames", type=int, default=9, help="frames in the montage (default %(default)s)")
    parser.add_argument("--no-progress", action="store_true")
    return _detect(parser.parse_args(argv))


@handle_errors("duckiefollow dolo table3")
def _table3(a: argparse.Namespace) -> int:
    from dolo.evaluate.table3 import parse_row, table3_markdown

    text = table3_markdown([parse_row(r) for r in a.row])
    if a.output:
        Path(a.output).parent.mkdir(parents=True, exist_ok=True)
        Path(a.output).write_text(text)
        print(f"{a.output} written")
    else:
        print(text)
    return 0


def table3(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="duckiefollow dolo table3",
                                     description="our Table III (from eval.json files) beside the paper's")
    parser.add_argument("--row", action="append", required=True, help="LABEL=EVAL_DIR_OR_JSON, in table order")
    parser.add_argument("-o", "--output", default=None, help="markdown file (default: print)")
    return _table3(parser.parse_args(argv))


@handle_errors("duckiefollow dolo card")
def _card(a: argparse.Namespace) -> int:
    import json

    from dolo.evaluate.card import build_card
    from dolo.evaluate.table3 import parse_row

    card = build_card(Path(a.model), [parse_row(r) for r in a.eval], Path(a.latency) if a.latency else None)
    Path(a.output).parent.mkdir(parents=True, exist_ok=True)
    Path(a.output).write_text(json.dumps(card, indent=1) + "\n")
    print(f"{a.output}: {len(card['metrics'])} evaluated splits")
    return 0


def card(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="duckiefollow dolo card",
                                     description="a model's card: its metadata, metrics and latency as JSON")
    parser.add_argument("--model", required=True)
    parser.add_argument("--eval", action="append", required=True, help="NAME=EVAL_DIR_OR_JSON (repeat)")
    parser.add_argument("--latency", default=None, help="benchmarks/dolo_latency.py --json output")
    parser.add_argument("-o", "--output", required=True)
    return _card(parser.parse_args(argv))
