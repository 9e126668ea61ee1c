"""DOLO's training loop (no argument parsing; `duckiefollow dolo train` builds a TrainArgs and calls train()).

Optimiser: AdamW. The model trains from scratch or from a checkpoint on a few thousand images, with
small batches on a CPU; AdamW's per-parameter step sizes need far less learning-rate tuning than SGD
with momentum for that, and the cumulative link cutpoints (in the loss module) sit on a different scale
from the conv weights, which adaptive steps handle without a separate group rate. Weight decay goes to
conv/linear weights only (not to biases, BatchNorm or cutpoints, which decay would pull toward 0).

Schedule: linear warm-up then cosine down to ``lr * LR_FINAL``, stepped per batch so that resuming at
an epoch boundary lands on the same rate.

Checkpoint ``OUT/last.pt`` after every epoch holds everything needed to continue bit-for-bit: model, EMA,
loss module (CLM cutpoints), optimiser, scheduler, the epoch just finished, the model config and args.
"""

from __future__ import annotations

import dataclasses
import json
import math
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import torch
from tqdm import tqdm

from dolo.model import DoloConfig, DoloModel
from dolo.train.data import make_loader, split_dir
from dolo.train.ema import ModelEMA
from dolo.train.loss import DoloLoss, LossWeights

LR_FINAL = 0.01  # the cosine ends at lr * LR_FINAL
WARMUP_EPOCHS = 1.0
WEIGHT_DECAY = 5e-4
CHECKPOINT = "last.pt"
METRICS = "metrics.jsonl"
# Args that change what is trained; a resume with any of them different is refused. (workers, threads,
# progress and resume itself only change how fast or how visibly it runs.)
RUN_FIELDS = ("data", "size", "ordinal", "epochs", "batch", "lr", "input_hw", "seed", "init", "freeze_backbone",
              "boxes_only", "ordinal_weight", "loss_weights")


class TrainError(Exception):
    """A problem with what was asked (paths, checkpoints); the text says what and where."""


@dataclass
class TrainArgs:
    data: str
    out: str
    size: str = "n"
    ordinal: str = "ce"
    epochs: int = 50
    batch: int = 16
    lr: float = 1e-3
    input_hw: tuple[int, int] = (256, 320)
    seed: int = 0
    init: Optional[str] = None
    freeze_backbone: bool = False
    boxes_only: bool = False
    # w4 = w5 for the distance and rotation bins; None: Table II's for the head (CE 0.1, CLL 0.001)
    ordinal_weight: Optional[float] = None
    # Any LossWeights field by name, over the head's defaults (and over ordinal_weight), e.g. {"obj": 0.5}
    loss_weights: Optional[dict] = None
    workers: int = 0
    threads: int = 2
    resume: bool = False
    progress: bool = True

    def run_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["input_hw"] = list(self.input_hw)
        return {k: d[k] for k in RUN_FIELDS}


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def lr_factor(step: int, total: int, warmup: int) -> float:
    """Multiplier of the base rate at optimiser step ``step`` (0-based)."""
    if step < warmup:
        return (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return LR_FINAL + (1.0 - LR_FINAL) * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def param_groups(params, loss_module: DoloLoss, lr: float) -> list[dict]:
    decay, no_decay = [], []
    for p in params:
        (decay if p.ndim > 1 else no_decay).append(p)  # conv weights decay; biases, BN and scalars do not
    no_decay += [p for p in loss_module.parameters() if p.requires_grad]
    groups = [{"params": decay, "weight_decay": WEIGHT_DECAY}, {"params": no_decay, "weight_decay": 0.0}]
    return [g for g in groups if g["params"]]


def _check_data(args: TrainArgs) -> None:
    root = Path(args.data)
    if not root.is_dir():
        raise TrainError(f"data folder {root} does not exist")
    train_dir = split_dir(root, "train")
    if not train_dir.is_dir():
        raise TrainError(f"no train split at {train_dir} (export the dataset first: duckiefollow dolo dataset)")


def _loader(args: TrainArgs, split: str):
    """The split's loader; a broken export (missing files, labels out of step) is a TrainError naming it."""
    try:
        return make_loader(Path(args.data), split, args.batch, tuple(args.input_hw), args.seed, args.workers)
    except (FileNotFoundError, ValueError) as err:
        raise TrainError(f"the {split} split of {args.data} cannot be read: {err}") from err


def _config_mismatch(saved: dict, wanted: dict) -> Optional[str]:
    for key in sorted(set(saved) | set(wanted)):
        if saved.get(key) != wanted.get(key):
            return f"{key}: checkpoint has {saved.get(key)!r}, this run has {wanted.get(key)!r}"
    return None


def _load_init(model: DoloModel, path: str) -> None:
    p = Path(path)
    if not p.is_file():
        raise TrainError(f"--init checkpoint {p} does not exist")
    ckpt = torch.load(p, map_location="cpu", weights_only=False)
    cfg = ckpt.get("config")
    if cfg is not None:
        diff = _config_mismatch(cfg, model.cfg.to_dict())
        # The ordinal head may differ (a boxes-only stage feeding a CE or CLM run); anything else must match.
        if diff and not diff.startswith("ordinal:"):
            raise TrainError(f"--init {p} is a model of another config; {diff}")
    state = ckpt["ema"]["model"] if "ema" in ckpt else ckpt.get("model", ckpt)
    own = model.state_dict()
    usable = {k: v for k, v in state.items() if k in own and own[k].shape == v.shape}
    if not usable:
        raise TrainError(f"--init {p} has no weights that fit this model")
    model.load_state_dict(usable, strict=False)


def _val_loss(model: torch.nn.Module, loss_fn: DoloLoss, loader) -> dict:
    model.eval()
    sums: dict[str, float] = {}
    total, batches = 0.0, 0
    with torch.no_grad():
        for images, targets in loader:
            _, raw = model(images)
            loss, terms = loss_fn(raw, targets)
            total += float(loss)
            batches += 1
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + v
    return {"loss": total / max(1, batches), **{k: v / max(1, batches) for k, v in sums.items()}}


def train(args: TrainArgs, stop_after: Optional[int] = None) -> list[dict]:
    """Train (or continue) into ``args.out``; returns the metrics lines of the epochs run now.

    ``stop_after``: return once this many epochs (counted from 1) are done and checkpointed, as an
    interruption at that epoch boundary would; a rerun continues from there."""
    torch.set_num_threads(max(1, args.threads))
    _check_data(args)
    out = Path(args.out)
    ckpt_path = out / CHECKPOINT
    resume_state = None
    if ckpt_path.exists():
        resume_state = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        diff = _config_mismatch(resume_state.get("run", {}), args.run_dict())
        if diff:
            raise TrainError(f"{ckpt_path} is from a different run ({diff}); use another --out or the same args")
    elif args.resume:
        raise TrainError(f"--resume: no checkpoint at {ckpt_path}")
    out.mkdir(parents=True, exist_ok=True)

    seed_everything(args.seed)
    cfg = DoloConfig.preset(args.size, ordinal=args.ordinal, input_hw=tuple(args.input_hw))
    model = DoloModel(cfg)
    if args.init and resume_state is None:
        _load_init(model, args.init)
    overrides = {} if args.ordinal_weight is None else {"dist": args.ordinal_weight, "rot": args.ordinal_weight}
    overrides.update(args.loss_weights or {})
    unknown = set(overrides) - {f.name for f in dataclasses.fields(LossWeights)}
    if unknown:
        raise TrainError(f"unknown loss weight(s) {', '.join(sorted(unknown))}; "
                         f"known: {', '.join(f.name for f in dataclasses.fields(LossWeights))}")
    weights = LossWeights.for_head(args.ordinal, **overrides)
    if args.boxes_only:  # domain adaptation on boxes only: no ordinal or continuous supervision
        weights = dataclasses.replace(weights, dist=0.0, rot=0.0, dist_m=0.0, yaw=0.0)
    loss_fn = DoloLoss.for_model_config(cfg, weights=weights)
    if args.freeze_backbone:
        for p in model.backbone.parameters():
            p.requires_grad_(False)
        params = model.head_parameters()
    else:
        params = list(model.parameters())
    optimiser = torch.optim.AdamW(param_groups(params, loss_fn, args.lr), lr=args.lr)

    train_loader = _loader(args, "train")
    val_loader = _loader(args, "val") if split_dir(Path(args.data), "val").is_dir() else None
    nb = len(train_loader)
    if nb == 0:
        raise TrainError(f"the train split at {split_dir(Path(args.data), 'train')} has no images")
    total_steps = nb * args.epochs
    warmup = max(1, min(int(WARMUP_EPOCHS * nb), total_steps // 3))
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimiser, lambda s: lr_factor(s, total_steps, warmup))
    ema = ModelEMA(model)

    start_epoch = 0
    if resume_state is not None:
        model.load_state_dict(resume_state["model"])
        ema.load_state_dict(resume_state["ema"])
        loss_fn.load_state_dict(resume_state["loss"])
        optimiser.load_state_dict(resume_state["optimizer"])
        scheduler.load_state_dict(resume_state["scheduler"])
        start_epoch = int(resume_state["epoch"]) + 1
    if start_epoch >= args.epochs:
        print(f"{ckpt_path}: all {args.epochs} epochs already done")
        return []

    lines = []
    for epoch in range(start_epoch, args.epochs):
        started = time.monotonic()
        # Seeded per epoch: a resumed run draws exactly what an uninterrupted one would from here on.
        seed_everything(args.seed * 1000 + epoch)
        train_loader.set_epoch(epoch)
        model.train()
        if args.freeze_backbone:
            model.backbone.eval()  # frozen means frozen: BatchNorm running statistics stay as loaded too
        sums: dict[str, float] = {}
        total_sum, images = 0.0, 0
        bar = tqdm(train_loader, desc=f"epoch {epoch + 1}/{args.epochs}", unit="batch", disable=not args.progress)
        for i, (batch_images, targets) in enumerate(bar):
            loss, terms = loss_fn(model(batch_images), targets)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, max_norm=10.0)  # one bad batch early on must not blow up
            optimiser.step()
            scheduler.step()
            ema.update(model)
            total_sum += float(loss.detach())
            images += batch_images.shape[0]
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + v
            bar.set_postfix({k: f"{v / (i + 1):.4f}" for k, v in sums.items()}, refresh=False)
        bar.close()
        seconds = time.monotonic() - started
        line = {"epoch": epoch + 1, "train": {"loss": total_sum / nb, **{k: v / nb for k, v in sums.items()}},
                "lr": optimiser.param_groups[0]["lr"], "images": images, "seconds": round(seconds, 3),
                "images_per_s": round(images / seconds, 2) if seconds > 0 else None}
        if val_loader is not None:
            line["val"] = _val_loss(ema.ema, loss_fn, val_loader)
        torch.save({"model": model.state_dict(), "ema": ema.state_dict(), "loss": loss_fn.state_dict(),
                    "optimizer": optimiser.state_dict(), "scheduler": scheduler.state_dict(), "epoch": epoch,
                    "config": cfg.to_dict(), "run": args.run_dict(), "args": dataclasses.asdict(args)},
                   out / (CHECKPOINT + ".tmp"))
        (out / (CHECKPOINT + ".tmp")).replace(ckpt_path)  # never a half-written last.pt
        with open(out / METRICS, "a") as f:
            f.write(json.dumps(line) + "\n")
        lines.append(line)
        if stop_after is not None and epoch + 1 >= stop_after:
            break
    return lines
