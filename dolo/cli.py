"""`duckiefollow dolo SUBCOMMAND`: the DOLO learned tracker's tools (dataset, train; and from
``dolo.cli_model``: export, eval, detect, table3).

    duckiefollow dolo dataset -o runs/dolo --images 3000 --seed 0

`dataset` plans the episodes (`DIR/plan.json`), runs the generator in the sim's environment
(`python -m dolo.dataset.generate`, which renders and labels the frames from ground truth),
shows its progress, and then writes the splits, the manifest and README, the YOLO export and
a contact sheet. Rerunning the same command continues an interrupted run; a different command
into the same folder is refused.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Optional, Sequence

from tqdm import tqdm

from dolo import cli_model
from dolo.dataset import colour_masks, contact_sheet, export, manifest
from dolo.dataset import plan as plans
from dolo.dataset import splits as splitting
from tools.child import _die_with_parent
from tools.process_table import REPO, interpreter

FULL_SET_IMAGES = 3000  # at least this many on the paper's maps: the sheet is copied to docs/
DOCS_SHEET = REPO / "docs" / "dolo_dataset_contact_sheet.png"
DOCS_PAGE = REPO / "docs" / "dolo_dataset.md"
STOP_GRACE_S = 5.0

# Asks the sim's environment (where duckietown-world is installed) which names it resolves; one JSON line back.
_MAP_CHECK = """
import json, sys
from services.sim import simulator
out = {}
for name in sys.argv[1:]:
    try:
        out[name] = {"ok": simulator.resolve_map(name)}
    except simulator.SimSetupError as err:
        out[name] = {"error": str(err)}
print(json.dumps(out))
"""


class UserError(Exception):
    """Something the user asked for that cannot be done; the text says what and how to fix it."""


def check_maps(maps: Sequence[str]) -> None:
    """UserError naming each map the installed duckietown-world does not know, with close names."""
    for name in maps:
        if "/" in name or name.endswith((".yaml", ".yml")):
            raise UserError(f"map {name!r}: give a map name of the installed duckietown-world package, not a path "
                            "(episode folders are named after the map)")
    result = subprocess.run([interpreter("sim"), "-c", _MAP_CHECK, *maps], cwd=REPO, capture_output=True,
                            text=True, timeout=120)
    lines = [line for line in result.stdout.splitlines() if line.startswith("{")]
    if result.returncode != 0 or not lines:
        raise UserError(f"could not ask the sim's environment for its maps (exit {result.returncode}):\n"
                        + result.stderr.strip()[-1500:])
    errors = [entry["error"] for entry in json.loads(lines[-1]).values() if "error" in entry]
    if errors:
        # The sim's message also offers a map YAML path, which the sim takes but a dataset does not.
        raise UserError("\n".join(e.replace(", or pass a path to a map YAML", "") for e in errors))


def run_generator(out_dir: Path, plan: dict, log_path: Path, progress: bool = True,
                  argv: Optional[Sequence[str]] = None) -> None:
    """Run the generator on DIR/plan.json with the sim's interpreter, drawing its JSON progress lines as a bar
    (one step per (episode, image) reported, on top of the images of episodes already DONE).

    No timeout (a full set takes minutes); Ctrl-C or SIGTERM here stops the child (its process group,
    SIGTERM then SIGKILL) and leaves finished episodes for the next run to keep."""
    total = sum(e["images"] for e in plan["episodes"])
    already = sum(e["images"] for e in plan["episodes"] if plans.is_done(out_dir, e["id"]))
    if already == total:
        return
    plan_path = str(Path(out_dir) / "plan.json")
    # argv: a test double's command (it gets --plan PATH too); the real one runs in the sim's environment.
    argv = [*argv, "--plan", plan_path] if argv else [interpreter("sim"), "-m", "dolo.dataset.generate", "--plan",
                                                       plan_path]
    seen: set[tuple[str, int]] = set()
    with open(log_path, "a") as log:
        log.write(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} {shlex.join(argv)}\n")
        log.flush()
        # Own session: a Ctrl-C at the terminal reaches only us, and we stop the child ourselves, whole.
        child = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, stderr=log, stdin=subprocess.DEVNULL,
                                 text=True, start_new_session=True, preexec_fn=_die_with_parent)
        previous = signal.signal(signal.SIGTERM, _raise_interrupt)
        bar = tqdm(total=total, initial=already, unit="img", desc="dolo dataset", disable=not progress,
                   smoothing=0.05)
        try:
            for line in child.stdout:
                event = _progress(line)
                if event is None:
                    if line.strip():
                        log.write(f"(stdout) {line}")
                    continue
                key = (str(event.get("episode")), int(event.get("image", len(seen))))
                if key not in seen:
                    seen.add(key)
                    bar.update(1)
                    bar.set_postfix_str(str(event.get("episode")), refresh=False)
            code = child.wait()
        except KeyboardInterrupt:
            _stop(child)
            raise
        finally:
            bar.close()
            signal.signal(signal.SIGTERM, previous)
            if child.poll() is None:
                _stop(child)
    if code != 0:
        tail = [line for line in log_path.read_text(errors="replace").splitlines() if line.strip()]
        if code == 2 and tail:
            raise UserError(f"the generator refused the plan: {tail[-1]}")
        raise RuntimeError(f"the generator exited with {code}; its log {log_path} ends:\n" + "\n".join(tail[-15:]))


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _progress(line: str) -> Optional[dict]:
    try:
        message = json.loads(line)
    except json.JSONDecodeError:
        return None
    return message.get("progress") if isinstance(message, dict) else None


def _stop(child: subprocess.Popen) -> None:
    for sig, wait in ((signal.SIGTERM, STOP_GRACE_S), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(child.pid, sig)
        except ProcessLookupError:
            return
        try:
            child.wait(wait)
            return
        except subprocess.TimeoutExpired:
            continue


def _timing(out_dir: Path, seconds: Optional[float]) -> float:
    """Generation seconds summed over every run into this folder (a resumed set counts all its runs)."""
    path = out_dir / "timing.json"
    runs = json.loads(path.read_text())["runs"] if path.exists() else []
    if seconds is not None:
        runs.append({"finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "seconds": round(seconds, 1)})
        path.write_text(json.dumps({"runs": runs}, indent=1) + "\n")
    return round(sum(r["seconds"] for r in runs), 1)


def finish(out_dir: Path, plan: dict, *, hold_out_map: Optional[str], command: str,
           seconds: Optional[float] = None, progress: bool = True) -> dict:
    """Splits, colour-mask agreement, YOLO export, manifest + README and contact sheet from finished episodes."""
    missing = [e["id"] for e in plan["episodes"] if not plans.is_done(out_dir, e["id"])]
    if missing:
        raise RuntimeError(f"{len(missing)} episodes have no DONE file (first: {missing[0]}); rerun to finish them")
    splits = splitting.make_splits(plan, hold_out_map)
    splitting.write_splits(out_dir, plan, splits, hold_out_map)
    labelled = [(plans.episode_dir(out_dir, e["id"]) / label["image"], label)
                for e in plan["episodes"] for label in plans.read_labels(out_dir, e["id"])]
    agreement = colour_masks.agreement(tqdm(labelled, desc="colour masks", unit="img", disable=not progress))
    if plan["options"].get("colour_mask_labels"):
        counts = export.export_yolo(out_dir, plan, splits, colour_masks.colour_mask_pairs, "colour masks (the paper's)")
    else:
        counts = export.export_yolo(out_dir, plan, splits)
    doc = manifest.build(out_dir, plan, splits, command=command, hold_out_map=hold_out_map, export=counts,
                         colour_masks=agreement, seconds=seconds)
    manifest.write(out_dir, doc)
    contact_sheet.write(out_dir, plan)
    return doc


Validate = Callable[[Sequence[str]], None]


def dataset(argv: Sequence[str], validate: Validate = check_maps, generator: Optional[Sequence[str]] = None) -> int:
    """The `dataset` subcommand; ``validate`` and ``generator`` are seams for tests (the real ones by default)."""
    parser = argparse.ArgumentParser(prog="duckiefollow dolo dataset", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", required=True, help="dataset folder (created; rerun to continue)")
    parser.add_argument("--maps", default=",".join(plans.PAPER_MAPS),
                        help="comma-separated map names of the installed duckietown-world (default: the paper's six)")
    parser.add_argument("--images", type=int, default=FULL_SET_IMAGES, help="images in all (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="dataset seed: same seed, same set")
    parser.add_argument("--episode-images", type=int, default=30, help="images per episode (default %(default)s)")
    parser.add_argument("--domain-rand-share", type=float, default=0.25,
                        help="share of episodes with the sim's domain randomisation (default %(default)s)")
    parser.add_argument("--colour-mask-labels", action="store_true",
                        help="export the paper's colour-mask boxes instead of ground truth "
                        "(their agreement with ground truth is measured either way)")
    parser.add_argument("--hold-out-map", default="auto",
                        help=f"map kept out of training, all its episodes in test_map; 'none', or 'auto' (default): "
                        f"{splitting.DEFAULT_HOLD_OUT} if among the maps, else the last map named, if two or more")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    out_dir = Path(args.output)
    maps = [m.strip() for m in args.maps.split(",") if m.strip()]
    if args.hold_out_map == "auto":
        hold_out = splitting.default_hold_out(maps)
    else:
        hold_out = None if args.hold_out_map.lower() in ("none", "") else args.hold_out_map
    command = shlex.join(["duckiefollow", "dolo", "dataset", *argv])
    try:
        validate(maps)
        plan = plans.make_plan(maps, args.images, args.seed, args.episode_images, args.domain_rand_share,
                               args.colour_mask_labels)
        splitting.make_splits(plan, hold_out)  # refuse a bad --hold-out-map before minutes of rendering
        plans.write_plan(out_dir, plan)
        started = time.monotonic()
        ran = not all(plans.is_done(out_dir, e["id"]) for e in plan["episodes"])
        try:
            run_generator(out_dir, plan, out_dir / "generate.log", progress=not args.no_progress, argv=generator)
        except KeyboardInterrupt:
            _timing(out_dir, time.monotonic() - started)  # an interrupted run's time counts toward the set's total
            raise
        seconds = _timing(out_dir, time.monotonic() - started if ran else None)
        doc = finish(out_dir, plan, hold_out_map=hold_out, command=command, seconds=seconds,
                     progress=not args.no_progress)
    except (UserError, plans.PlanError) as err:
        print(f"duckiefollow dolo dataset: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ninterrupted; finished episodes are kept: rerun the same command to continue into {out_dir}",
              file=sys.stderr)
        return 130
    total = doc["counts"]["total"]
    if maps == list(plans.PAPER_MAPS) and total["images"] >= FULL_SET_IMAGES:
        shutil.copyfile(out_dir / "contact_sheet.png", DOCS_SHEET)
        manifest.write_docs(doc, DOCS_PAGE, DOCS_SHEET.name)
        print(f"copied the contact sheet and the dataset's README to {DOCS_SHEET} and {DOCS_PAGE}")
    print(f"{out_dir}: {total['images']} images, {sum(total['boxes'].values())} boxes, "
          f"{total['empty_images']} empty, in {seconds / 60:.1f} min; see {out_dir / 'README.md'}")
    return 0


def _input_hw(text: str) -> tuple[int, int]:
    try:
        h, w = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--input takes HxW, e.g. 256x320, not {text!r}")
    return h, w


def _weights(text: str) -> dict:
    try:
        pairs = [item.split("=") for item in text.split(",") if item.strip()]
        return {name.strip(): float(value) for name, value in pairs}
    except ValueError:
        raise argparse.ArgumentTypeError(f"--loss-weights takes NAME=W,NAME=W, e.g. obj=0.5,rot=0.05, not {text!r}")


def train(argv: Sequence[str]) -> int:
    """The `train` subcommand: train DOLO on an exported dataset into OUT (last.pt, metrics.jsonl)."""
    parser = argparse.ArgumentParser(prog="duckiefollow dolo train",
                                     description="train DOLO; rerunning the same command continues from OUT/last.pt")
    parser.add_argument("--data", required=True, help="dataset folder (with yolo/train, optionally yolo/val)")
    parser.add_argument("--out", required=True, help="run folder, e.g. runs/dolo_train/NAME")
    parser.add_argument("--size", choices=("t", "n", "s"), default="n")
    parser.add_argument("--ordinal", choices=("ce", "clm"), default="ce")
    parser.add_argument("--epochs", type=int, default=50)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--lr", type=float, default=1e-3, help="AdamW base rate (default %(default)s)")
    parser.add_argument("--input", type=_input_hw, default=(256, 320), help="HxW (default 256x320)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--init", default=None, help="checkpoint to initialise the weights from")
    parser.add_argument("--freeze-backbone", action="store_true", help="train everything but the backbone")
    parser.add_argument("--boxes-only", action="store_true", help="zero the ordinal and continuous loss terms")
    parser.add_argument("--ordinal-weight", type=float, default=None,
                        help="loss weight of the distance and rotation bins (default: Table II's, CE 0.1, CLL 0.001)")
    parser.add_argument("--loss-weights", type=_weights, default=None, metavar="NAME=W,...",
                        help="override loss weights by name: box, obj, cls, dist, rot, dist_m, yaw")
    parser.add_argument("--workers", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default %(default)s)")
    parser.add_argument("--resume", action="store_true", help="require OUT/last.pt and continue from it")
    parser.add_argument("--no-progress", action="store_true")
    return _train(parser.parse_args(argv))


@cli_model.handle_errors("duckiefollow dolo train",
                on_interrupt=lambda a: f"rerun the same command to continue from {Path(a.out) / 'last.pt'}")
def _train(a: argparse.Namespace) -> int:
    from dolo.train import trainer  # torch loads only for this subcommand

    args = trainer.TrainArgs(data=a.data, out=a.out, size=a.size, ordinal=a.ordinal, epochs=a.epochs, batch=a.batch,
                             lr=a.lr, input_hw=a.input, seed=a.seed, init=a.init, freeze_backbone=a.freeze_backbone,
                             boxes_only=a.boxes_only, ordinal_weight=a.ordinal_weight, loss_weights=a.loss_weights,
                             workers=a.workers,
                             threads=a.threads, resume=a.resume,
                             progress=not a.no_progress)
    trainer.train(args)
    print(f"{a.out}: {trainer.CHECKPOINT} and {trainer.METRICS} written")
    return 0


SUBCOMMANDS = {"dataset": (dataset, "render and label the DOLO dataset in the sim"),
               "train": (train, "train the DOLO model on an exported dataset"),
               "export": (cli_model.export, "a training checkpoint to ONNX with metadata"),
               "eval": (cli_model.evaluate, "score an exported model on dataset splits (Table III)"),
               "detect": (cli_model.detect, "run an exported model on images, write predictions JSON"),
               "table3": (cli_model.table3, "our Table III from eval results, beside the paper's"),
               "card": (cli_model.card, "a shipped model's card (models/dolo.json): metadata, metrics, latency")}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in SUBCOMMANDS:
        lines = ["usage: duckiefollow dolo SUBCOMMAND [ARGS...]", "", "subcommands:"]
        lines += [f"  {name:<10} {doc}" for name, (_, doc) in SUBCOMMANDS.items()]
        known = not argv or argv[0] in ("-h", "--help")
        print(("" if known else f"duckiefollow dolo: unknown subcommand {argv[0]!r}\n\n") + "\n".join(lines),
              file=sys.stdout if known else sys.stderr)
        return 0 if known else 2
    return SUBCOMMANDS[argv[0]][0](argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
