"""`duckiefollow dolo export`: a training checkpoint to an ONNX model with its metadata.

The EMA weights are exported (what validation scored). The graph decodes boxes and leaves NMS out
(``dolo.model.onnx_export``); the metadata (``dolo.infer.metadata``) adds what decoding needs and where
the model came from: the training commands (the chain of ``--init`` checkpoints, oldest first), the
dataset, its labels hash, the epochs and the training seconds summed from each run's metrics.jsonl.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Optional

import torch

from dolo.infer import metadata
from dolo.model import DoloConfig, DoloModel
from dolo.model.onnx_export import export_onnx
from dolo.train.loss import DoloLoss
from dolo.train.trainer import METRICS, TrainArgs, TrainError

OPSET = 17
# Flags of `dolo train` per TrainArgs field, in the order a person would write them (defaults left out).
_FLAGS = (("data", "--data"), ("out", "--out"), ("size", "--size"), ("ordinal", "--ordinal"), ("epochs", "--epochs"),
          ("batch", "--batch"), ("lr", "--lr"), ("input_hw", "--input"), ("seed", "--seed"), ("init", "--init"),
          ("freeze_backbone", "--freeze-backbone"), ("boxes_only", "--boxes-only"),
          ("ordinal_weight", "--ordinal-weight"), ("loss_weights", "--loss-weights"), ("threads", "--threads"))


def train_command(args: dict) -> str:
    """The `duckiefollow dolo train` command line that a checkpoint's args stand for."""
    defaults = TrainArgs(data="", out="")
    words = ["duckiefollow", "dolo", "train"]
    for name, flag in _FLAGS:
        value = args.get(name)
        if name in ("data", "out"):
            words += [flag, str(value)]
            continue
        default = getattr(defaults, name)
        if name == "input_hw":
            value, default = tuple(value), tuple(default)
        if value is None or value == default:
            continue
        if isinstance(value, bool):
            words.append(flag)
        elif name == "input_hw":
            words += [flag, f"{value[0]}x{value[1]}"]
        elif name == "loss_weights":
            words += [flag, ",".join(f"{k}={v:g}" for k, v in value.items())]
        else:
            words += [flag, str(value)]
    return shlex.join(words)


def load_checkpoint(path: Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise TrainError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # torch raises several kinds for a truncated or foreign file
        raise TrainError(f"checkpoint {path} cannot be read: {err}") from err
    if not isinstance(ckpt, dict) or not {"config", "ema", "loss", "args"} <= set(ckpt):
        raise TrainError(f"{path} is not a `duckiefollow dolo train` checkpoint (no config/ema/loss/args)")
    return ckpt


def _run_seconds(out_dir: Path) -> tuple[float, int]:
    """Training seconds and epochs logged in a run folder's metrics.jsonl (0, 0 if none)."""
    path = Path(out_dir) / METRICS
    if not path.is_file():
        return 0.0, 0
    lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return float(sum(line.get("seconds", 0.0) for line in lines)), len(lines)


def training_history(ckpt: dict, depth: int = 0) -> list[dict]:
    """[{command, seconds, epochs}] for this checkpoint and the ones it was initialised from, oldest first."""
    args = ckpt["args"]
    history = []
    init = args.get("init")
    if init and depth < 8 and Path(init).is_file():
        try:
            history = training_history(load_checkpoint(Path(init)), depth + 1)
        except TrainError:
            history = [{"command": f"(initialised from {init}, unreadable)"}]
    seconds, epochs = _run_seconds(Path(args["out"]))
    history.append({"command": train_command(args), "epochs": epochs or int(ckpt.get("epoch", -1)) + 1,
                    "seconds": round(seconds, 1)})
    return history


def dataset_facts(data_dir: Path) -> tuple[dict, Optional[dict]]:
    """({dataset, labels_sha256, made_by}, the sim camera of its first plain frame) from a dataset folder."""
    data_dir = Path(data_dir)
    root = data_dir.parent if data_dir.name == "yolo" else data_dir
    facts: dict = {"dataset": str(root)}
    manifest = root / "manifest.json"
    if manifest.is_file():
        doc = json.loads(manifest.read_text())
        facts["labels_sha256"] = doc.get("labels_sha256_all")
        facts["made_by"] = doc.get("command")
    # The sim's own camera: a frame without domain randomisation, which also randomises the field of view.
    camera = None
    for labels in sorted((root / "episodes").glob("*/labels.jsonl")):
        for line in labels.read_text().splitlines():
            entry = json.loads(line) if line.strip() else {}
            if entry and not entry.get("domain_rand"):
                camera = {**entry["camera"], "width": entry["width"], "height": entry["height"]}
                break
        if camera:
            break
    return facts, camera


def export_checkpoint(checkpoint: Path, output: Path, camera: Optional[dict] = None, opset: int = OPSET) -> dict:
    """Write ``output`` (ONNX with metadata) from ``checkpoint``; returns the metadata document."""
    import onnx  # the train extra; the detector never needs it

    ckpt = load_checkpoint(checkpoint)
    cfg = DoloConfig.from_dict(ckpt["config"])
    model = DoloModel(cfg)
    model.load_state_dict(ckpt["ema"]["model"])
    model.eval()
    loss = DoloLoss.for_model_config(cfg)
    loss.load_state_dict(ckpt["loss"])
    facts, dataset_camera = dataset_facts(Path(ckpt["args"]["data"]))
    camera = camera or dataset_camera
    if camera is None:
        raise TrainError(f"no camera for the bearings: the dataset {facts['dataset']} has no episodes/*/labels.jsonl")
    history = training_history(ckpt)
    training = {**facts, "commands": [h["command"] for h in history], "history": history,
                "seconds": round(sum(h.get("seconds", 0.0) for h in history), 1),
                "checkpoint": str(checkpoint), "epoch": int(ckpt["epoch"]) + 1}
    doc = metadata.build(cfg.to_dict(), cfg.layout(), loss.export_meta(), camera, training)
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = output.with_name(output.name + ".tmp")
    export_onnx(model, tmp, opset=opset)
    graph = onnx.load(str(tmp))
    entry = graph.metadata_props.add()
    entry.key, entry.value = metadata.KEY, json.dumps(doc)
    graph.doc_string = "DOLO: duckiebot and duckie detector with distance and rotation heads (duckiefollow)"
    onnx.save(graph, str(tmp))
    tmp.replace(output)
    return doc
