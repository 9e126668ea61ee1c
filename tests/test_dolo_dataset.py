"""The DOLO dataset's main-environment side: plan, splits, manifest, YOLO export, colour masks, CLI.

Most tests run on a small synthetic dataset written here in the generator's layout (drawn
frames, labels that say where the drawing is), so they need no sim; the committed sample
of real frames (tests/data/dolo_sample) and the real generator are used where they exist.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from dolo import cli
from dolo.dataset import colour_masks, contact_sheet, export, manifest
from dolo.dataset import plan as plans
from dolo.dataset import splits as splitting
from shared import bins
from tests.procs import REPO, SIM_PYTHON

SAMPLE = REPO / "tests" / "data" / "dolo_sample"
MAPS = ("udem1", "loop_obstacles", "loop_dyn_duckiebots")
W, H = 640, 480


def _object(cls, box, distance, yaw, **extra):
    return {"class": cls, "box": box, "visible_fraction": 1.0, "truncated": False, "distance_m": distance,
            "bearing_rad": 0.0, "yaw_rad": yaw, "rear_distance_m": distance - 0.05 if cls == "duckiebot" else None,
            "distance_bin": bins.distance_bin(distance), "rotation_bin": bins.rotation_bin(yaw),
            "has_marker": extra.pop("has_marker", False), "leader": extra.pop("leader", False), **extra}


def _frame(k):
    """A drawn frame and its objects: a grey road, a blue block (duckiebot) and a yellow disc (duckie) that move
    with k; every third frame empty; one object with no box and one tiny box, which the export must skip."""
    image = np.full((H, W, 3), 60, np.uint8)
    objects = []
    if k % 3 == 0:
        return image, objects, "empty"
    x = 40 + 30 * k
    cv2.rectangle(image, (x, 200), (x + 80, 260), (110, 0, 0), -1)  # BGR dark blue, hue ~120
    objects.append(_object("duckiebot", [x, 200, x + 81, 261], 0.3 + 0.1 * k, 0.2 * (k - 3), leader=k % 2 == 0,
                           has_marker=k % 2 == 0))
    cv2.circle(image, (450, 350), 40, (0, 220, 255), -1)  # BGR yellow
    objects.append(_object("duckie", [410, 310, 491, 391], 1.2, 0.0))
    objects.append(_object("duckie", None, 2.0, 0.0, visible_fraction=0.0))
    objects.append(_object("duckiebot", [600, 100, 602, 130], 1.8, 3.0))
    return image, objects, "mixed"


def write_synthetic(out_dir: Path, plan: dict) -> None:
    """Episodes in the generator's layout (images, labels.jsonl, DONE last) for every plan episode."""
    for episode in plan["episodes"]:
        folder = plans.episode_dir(out_dir, episode["id"])
        (folder / "images").mkdir(parents=True, exist_ok=True)
        lines = []
        for k in range(episode["images"]):
            image, objects, scene = _frame(k)
            name = f"images/{k:06d}.jpg"
            cv2.imwrite(str(folder / name), image, [cv2.IMWRITE_JPEG_QUALITY, 95])
            lines.append(json.dumps({"image": name, "episode": episode["id"], "map": episode["map"], "frame": k,
                                     "width": W, "height": H, "domain_rand": episode["domain_rand"], "scene": scene,
                                     "negatives": [], "camera": {}, "objects": objects}))
        (folder / "labels.jsonl").write_text("\n".join(lines) + "\n")
        (folder / "DONE").write_text("")


@pytest.fixture
def synthetic(tmp_path):
    plan = plans.make_plan(MAPS, images=60, seed=3, episode_images=4)
    plans.write_plan(tmp_path, plan)
    write_synthetic(tmp_path, plan)
    return tmp_path, plan


# plan

def test_plan_is_deterministic_from_the_seed():
    a = plans.make_plan(plans.PAPER_MAPS, images=3000, seed=7)
    assert a == plans.make_plan(plans.PAPER_MAPS, images=3000, seed=7)
    b = plans.make_plan(plans.PAPER_MAPS, images=3000, seed=8)
    assert [e["seed"] for e in a["episodes"]] != [e["seed"] for e in b["episodes"]]
    assert sum(e["images"] for e in a["episodes"]) == 3000
    assert len({e["seed"] for e in a["episodes"]}) == len(a["episodes"])
    assert len({e["id"] for e in a["episodes"]}) == len(a["episodes"])
    assert all(e["images"] <= 30 for e in a["episodes"])
    share = sum(e["domain_rand"] for e in a["episodes"]) / len(a["episodes"])
    assert 0.2 <= share <= 0.3
    assert a["options"] == {"jpeg_quality": 95, "colour_mask_labels": False}
    # The seed of one episode depends on its seed, map and index only, not on the other maps.
    c = plans.make_plan(["udem1"], images=500, seed=7)
    assert {e["id"]: e["seed"] for e in c["episodes"]}["udem1-0003"] == \
        {e["id"]: e["seed"] for e in a["episodes"]}["udem1-0003"]


def test_plan_rejects_bad_arguments():
    with pytest.raises(plans.PlanError, match="twice"):
        plans.make_plan(["udem1", "udem1"], 10)
    with pytest.raises(plans.PlanError, match="fewer than one image per map"):
        plans.make_plan(["udem1", "loop_obstacles"], 1)
    with pytest.raises(plans.PlanError, match="domain-rand-share"):
        plans.make_plan(["udem1"], 10, domain_rand_share=1.5)


def test_a_different_plan_in_the_folder_is_refused(tmp_path):
    plans.write_plan(tmp_path, plans.make_plan(MAPS, 60, seed=1))
    plans.write_plan(tmp_path, plans.make_plan(MAPS, 60, seed=1))  # the same plan: continue
    with pytest.raises(plans.PlanError, match=r"seed 1 there, 2 now.*same arguments"):
        plans.write_plan(tmp_path, plans.make_plan(MAPS, 60, seed=2))
    with pytest.raises(plans.PlanError, match="60 images there, 90 now"):
        plans.write_plan(tmp_path, plans.make_plan(MAPS, 90, seed=1))


# splits

def test_splits_share_no_episode_and_hold_the_map_out():
    plan = plans.make_plan(plans.PAPER_MAPS, images=3000, seed=0)
    splits = splitting.make_splits(plan, "loop_dyn_duckiebots")
    assert splits == splitting.make_splits(plan, "loop_dyn_duckiebots")
    owner = splitting.split_of(splits)  # raises on an episode in two splits
    assert sorted(owner) == sorted(e["id"] for e in plan["episodes"])
    by_id = {e["id"]: e for e in plan["episodes"]}
    for name in ("train", "val", "test"):
        maps = {by_id[i]["map"] for i in splits[name]}
        assert "loop_dyn_duckiebots" not in maps
        assert maps == set(plans.PAPER_MAPS) - {"loop_dyn_duckiebots"}  # every training map in every split
    assert {by_id[i]["map"] for i in splits["test_map"]} == {"loop_dyn_duckiebots"}
    train_share = len(splits["train"]) / (len(owner) - len(splits["test_map"]))
    assert 0.6 <= train_share <= 0.8  # 70 % up to whole episodes per map
    assert splits != splitting.make_splits(plan, "loop_dyn_duckiebots", seed=1)
    for name in ("train", "val", "test"):  # stratified: every split has its share of domain randomisation
        assert 0.15 <= sum(by_id[i]["domain_rand"] for i in splits[name]) / len(splits[name]) <= 0.35, name


def test_splits_cover_every_episode_once_for_any_size():
    for images in range(1, 40):
        for share in (0.0, 0.25, 0.6, 0.95, 1.0):
            plan = plans.make_plan(["udem1", "4way"], images * 2, episode_images=2, domain_rand_share=share)
            splits = splitting.make_splits(plan, None)
            ids = [i for name in splitting.SPLITS for i in splits[name]]
            assert sorted(ids) == sorted(e["id"] for e in plan["episodes"]), (images, share)


def test_splits_refuse_a_hold_out_map_outside_the_plan():
    plan = plans.make_plan(["udem1", "loop_obstacles"], 100)
    with pytest.raises(plans.PlanError, match="not one of this dataset's maps"):
        splitting.make_splits(plan, "ETH_small_intersect")
    with pytest.raises(plans.PlanError, match="only map"):
        splitting.make_splits(plans.make_plan(["udem1"], 10), "udem1")
    assert splitting.make_splits(plans.make_plan(["udem1"], 10), None)["test_map"] == []
    assert splitting.default_hold_out(list(plans.PAPER_MAPS)) == "loop_dyn_duckiebots"
    assert splitting.default_hold_out(["udem1", "4way"]) == "4way"
    assert splitting.default_hold_out(["udem1"]) is None


# manifest

def test_manifest_counts_match_the_labels(synthetic):
    out_dir, plan = synthetic
    splits = splitting.make_splits(plan, "loop_dyn_duckiebots")
    doc = manifest.build(out_dir, plan, splits, command="test", hold_out_map="loop_dyn_duckiebots")
    labels = list(plans.iter_labels(out_dir, plan))
    kept = [o for label in labels for o in label["objects"] if export.clipped_box(o, W, H) is not None]
    total = doc["counts"]["total"]
    assert total["images"] == len(labels) == 60
    assert total["empty_images"] == sum(1 for label in labels if label["frame"] % 3 == 0)
    assert total["boxes"] == {c: sum(o["class"] == c for o in kept) for c in export.CLASSES}
    assert total["instances"]["duckie"] == sum(o["class"] == "duckie" for label in labels for o in label["objects"])
    assert sum(g["images"] for g in doc["counts"]["per_map"].values()) == 60
    assert sum(g["images"] for g in doc["counts"]["per_split"].values()) == 60
    assert doc["counts"]["per_split"]["test_map"]["images"] == doc["counts"]["per_map"]["loop_dyn_duckiebots"]["images"]
    bots = doc["counts"]["per_class"]["duckiebot"]
    assert sum(bots["distance_bins"].values()) == sum(bots["rotation_bins"].values()) == total["boxes"]["duckiebot"]
    assert bots["no_box"] == sum(o["class"] == "duckiebot" for label in labels for o in label["objects"]) \
        - total["boxes"]["duckiebot"]
    assert total["markerless_share"] == pytest.approx(
        sum(o["class"] == "duckiebot" and not o["has_marker"] for o in kept) / total["boxes"]["duckiebot"], abs=1e-4)
    assert set(doc["labels_sha256"]) == {e["id"] for e in plan["episodes"]}
    same = manifest.build(out_dir, plan, splits, command="test", hold_out_map="loop_dyn_duckiebots")
    assert same["labels_sha256_all"] == doc["labels_sha256_all"]
    json_path, md_path = manifest.write(out_dir, doc)
    text = md_path.read_text()
    assert "| udem1 |" in text and "Held out of training: **loop_dyn_duckiebots**" in text
    assert json.loads(json_path.read_text())["counts"]["total"]["images"] == 60


# export

def test_yolo_export_round_trips_the_boxes(synthetic):
    out_dir, plan = synthetic
    splits = splitting.make_splits(plan, "loop_dyn_duckiebots")
    counts = export.export_yolo(out_dir, plan, splits)
    root = out_dir / "yolo"
    assert counts["splits"]["test_map"]["images"] == sum(len(plans.read_labels(out_dir, i)) for i in splits["test_map"])
    assert set(counts["links"]) <= {"hardlink", "symlink"}  # never copies on one filesystem
    for split, ids in splits.items():
        extras = [json.loads(line) for line in (root / split / "extra.jsonl").read_text().splitlines()]
        assert len(extras) == sum(len(plans.read_labels(out_dir, i)) for i in ids)
        for extra in extras:
            stem = Path(extra["image"]).stem
            episode_id, frame = stem.rsplit("_", 1)
            label = plans.read_labels(out_dir, episode_id)[int(frame)]
            assert os.path.samefile(root / split / extra["image"], plans.episode_dir(out_dir, episode_id)
                                    / label["image"])
            got = export.read_yolo(root / split / "labels" / f"{stem}.txt", W, H)
            want = [(export.CLASSES.index(o["class"]), o["box"]) for o in label["objects"]
                    if o["box"] is not None and o["box"][2] - o["box"][0] >= 4]
            assert [c for c, _ in got] == [c for c, _ in want]
            for (_, a), (_, b) in zip(got, want):
                assert np.allclose(a, b, atol=1e-3 * W)
            # extra.jsonl: one entry per text line, same order, with the label's bins.
            assert [e["class"] for e in extra["boxes"]] == [export.CLASSES[c] for c, _ in got]
            kept = [o for o in label["objects"] if export.clipped_box(o, W, H) is not None]
            assert [e["distance_bin"] for e in extra["boxes"]] == [o["distance_bin"] for o in kept]
    data = __import__("yaml").safe_load((root / "data.yaml").read_text())
    assert data["names"] == {0: "duckiebot", 1: "duckie"} and data["train"] == "train/images"
    assert Path(data["path"]) == root.resolve()
    assert counts["splits"]["train"]["skipped_objects"] > 0  # the hidden duckie and the tiny duckiebot


# colour masks

def test_colour_mask_boxes_agree_on_drawn_frames(synthetic):
    out_dir, plan = synthetic
    labelled = [(plans.episode_dir(out_dir, e["id"]) / label["image"], label)
                for e in plan["episodes"][:2] for label in plans.read_labels(out_dir, e["id"])]
    result = colour_masks.agreement(labelled)
    duckie = result["classes"]["duckie"]
    assert duckie["mean_iou"] > 0.9 and duckie["share_iou_ge_0_5"] == 1.0
    assert result["classes"]["duckiebot"]["false_box_share"] == 0.0  # empty frames give no box
    # Two duckiebots in a frame, one colour box: the tiny one is not exported, so one box per frame scores.
    assert result["classes"]["duckiebot"]["mean_iou"] > 0.9
    assert colour_masks.iou([0, 0, 10, 10], [5, 0, 15, 10]) == pytest.approx(1 / 3)


def test_yolo_export_can_take_the_colour_mask_boxes(synthetic):
    out_dir, plan = synthetic
    splits = splitting.make_splits(plan, "loop_dyn_duckiebots")
    counts = export.export_yolo(out_dir, plan, splits, colour_masks.colour_mask_pairs, "colour masks")
    assert counts["label_source"] == "colour masks"
    episode_id = splits["train"][0]
    label = plans.read_labels(out_dir, episode_id)[1]  # a mixed frame: one blue block, one yellow disc
    got = dict(export.read_yolo(out_dir / "yolo" / "train" / "labels" / f"{episode_id}_000001.txt", W, H))
    assert colour_masks.iou(got[0], label["objects"][0]["box"]) > 0.9
    assert colour_masks.iou(got[1], label["objects"][1]["box"]) > 0.9
    extra = json.loads((out_dir / "yolo" / "train" / "extra.jsonl").read_text().splitlines()[1])
    assert [e["distance_m"] for e in extra["boxes"]] == [label["objects"][0]["distance_m"],
                                                         label["objects"][1]["distance_m"]]


@pytest.mark.skipif(not (SAMPLE / "episodes").exists(), reason="the committed sample (tests/data/dolo_sample) is "
                    "not there yet")
def test_colour_mask_agreement_on_the_committed_sample():
    labelled = []
    for labels_file in sorted((SAMPLE / "episodes").glob("*/labels.jsonl")):
        for line in labels_file.read_text().splitlines():
            if line.strip():
                label = json.loads(line)
                labelled.append((labels_file.parent / label["image"], label))
    result = colour_masks.agreement(labelled)
    assert result["images"] == len(labelled) > 0
    for name, entry in result["classes"].items():
        if entry["boxes"]:
            assert 0.0 <= entry["mean_iou"] <= 1.0 and 0.0 <= entry["share_iou_ge_0_5"] <= 1.0, name


@pytest.mark.skipif(not (SAMPLE / "plan.json").exists(), reason="the committed sample is not there yet")
def test_the_main_side_on_real_generator_frames(tmp_path):
    """Splits, YOLO export, manifest, colour masks and sheet on a copy of the committed sample (real frames)."""
    import shutil
    out_dir = tmp_path / "sample"
    shutil.copytree(SAMPLE, out_dir)
    plan = plans.read_plan(out_dir)
    doc = cli.finish(out_dir, plan, hold_out_map="regress_4way_adam", command="test", progress=False)
    labels = list(plans.iter_labels(out_dir, plan))
    assert doc["counts"]["total"]["images"] == len(labels) == 16
    assert doc["counts"]["per_split"]["test_map"]["images"] == 8 and doc["counts"]["per_split"]["train"]["images"] == 8
    kept = sum(export.clipped_box(o, W, H) is not None for label in labels for o in label["objects"])
    assert sum(doc["counts"]["total"]["boxes"].values()) == kept
    for split in ("train", "test_map"):
        for label_file in sorted((out_dir / "yolo" / split / "labels").glob("*.txt")):
            episode_id, frame = label_file.stem.rsplit("_", 1)
            label = plans.read_labels(out_dir, episode_id)[int(frame)]
            want = [b for o in label["objects"] for b in [export.clipped_box(o, W, H)] if b is not None]
            got = [box for _, box in export.read_yolo(label_file, W, H)]
            assert len(got) == len(want) and all(np.allclose(a, b, atol=0.01) for a, b in zip(got, want))
    assert doc["colour_masks"]["images"] == 16
    assert (out_dir / "contact_sheet.png").exists() and "Per map (Table I)" in (out_dir / "README.md").read_text()


def test_contact_sheet_draws_a_grid(synthetic):
    out_dir, plan = synthetic
    picked = contact_sheet.pick(out_dir, plan, 16)
    assert len(picked) == 16 and {label["map"] for _, label in picked} == set(MAPS)
    assert {label["scene"] for _, label in picked} == {"empty", "mixed"}
    path = contact_sheet.write(out_dir, plan)
    sheet = cv2.imread(str(path))
    assert sheet.shape == (4 * contact_sheet.TILE[1], 4 * contact_sheet.TILE[0], 3)


# CLI

def _no_check(maps):
    pass


def test_cli_finishes_a_generated_folder_without_rerunning_it(synthetic, capsys):
    out_dir, plan = synthetic
    argv = ["-o", str(out_dir), "--maps", ",".join(MAPS), "--images", "60", "--seed", "3", "--episode-images", "4",
            "--no-progress"]
    assert cli.dataset(argv, validate=_no_check) == 0  # every episode DONE: the generator is not started
    for name in ("splits.json", "manifest.json", "README.md", "contact_sheet.png", "yolo/data.yaml"):
        assert (out_dir / name).exists(), name
    doc = json.loads((out_dir / "manifest.json").read_text())
    assert doc["command"].startswith("duckiefollow dolo dataset -o ")
    assert doc["colour_masks"]["images"] == 60 and doc["export"]["label_source"] == "ground truth"
    assert "60 images" in capsys.readouterr().out


def test_cli_refuses_a_conflicting_resume(synthetic, capsys):
    out_dir, _ = synthetic
    argv = ["-o", str(out_dir), "--maps", ",".join(MAPS), "--images", "90", "--seed", "3", "--episode-images", "4"]
    assert cli.dataset(argv, validate=_no_check) == 2
    err = capsys.readouterr().err
    assert "holds a different dataset" in err and "60 images there, 90 now" in err


def test_cli_refuses_a_hold_out_map_it_does_not_have(tmp_path, capsys):
    argv = ["-o", str(tmp_path), "--maps", "udem1,loop_obstacles", "--images", "10", "--hold-out-map", "4way"]
    assert cli.dataset(argv, validate=_no_check) == 2
    assert "--hold-out-map 4way is not one of" in capsys.readouterr().err
    assert not (tmp_path / "plan.json").exists()


@pytest.mark.skipif(not Path(SIM_PYTHON).exists(), reason="no sim environment (.venv-sim)")
def test_cli_rejects_an_unknown_map_with_close_names(tmp_path, capsys):
    argv = ["-o", str(tmp_path), "--maps", "udem1,udem2,ETH_smal_intersect", "--images", "10"]
    assert cli.dataset(argv) == 2
    err = capsys.readouterr().err
    assert "unknown map 'udem2'" in err and "did you mean" in err and "udem1" in err
    assert "unknown map 'ETH_smal_intersect'" in err and "ETH_small_intersect" in err
    assert not (tmp_path / "plan.json").exists()
    with pytest.raises(cli.UserError, match="not a path"):
        cli.check_maps(["maps/mine.yaml"])


def test_cli_names_its_subcommands(capsys):
    assert cli.main([]) == 0 and "dataset" in capsys.readouterr().out
    assert cli.main(["nope"]) == 2 and "unknown subcommand 'nope'" in capsys.readouterr().err


# A stand-in for the generator (run as `python -c`, from the repo root): it keeps the agreed protocol (skips DONE
# episodes, JSON progress lines on stdout, logs on stderr, exit 2 with one line on a user error) and draws the
# synthetic frames. MODE: "ok", "refuse" (exit 2), "hang" (stalls after its first episode).
FAKE_GENERATOR = """
import json, os, sys, time
from pathlib import Path
from dolo.dataset import plan as plans
from tests.test_dolo_dataset import write_synthetic
path = Path(sys.argv[sys.argv.index("--plan") + 1])
plan, out = json.loads(path.read_text()), path.parent
(out / "fake.pid").write_text(str(os.getpid()))
if MODE == "refuse":
    print("generate: option jpeg_quality must be 1..100", file=sys.stderr)
    sys.exit(2)
for episode in plan["episodes"]:
    if plans.is_done(out, episode["id"]):
        continue
    print("rendering", episode["id"], file=sys.stderr, flush=True)
    write_synthetic(out, {"episodes": [episode]})
    for k in range(episode["images"]):
        print(json.dumps({"progress": {"episode": episode["id"], "image": k, "images_done": k + 1}}), flush=True)
    if MODE == "hang":
        time.sleep(120)
"""


def _fake(mode):
    return [sys.executable, "-c", f"MODE = {mode!r}\n" + FAKE_GENERATOR]


def _argv(out_dir):
    return ["-o", str(out_dir), "--maps", ",".join(MAPS), "--images", "24", "--seed", "5", "--episode-images", "4",
            "--no-progress"]


def test_cli_runs_the_generator_and_resumes_where_it_stopped(tmp_path):
    out_dir = tmp_path / "set"
    assert cli.dataset(_argv(out_dir), validate=_no_check, generator=_fake("ok")) == 0
    plan = plans.read_plan(out_dir)
    assert all(plans.is_done(out_dir, e["id"]) for e in plan["episodes"])
    def rendered():
        return [line for line in (out_dir / "generate.log").read_text().splitlines() if line.startswith("rendering")]
    assert len(rendered()) == len(plan["episodes"])
    first = json.loads((out_dir / "manifest.json").read_text())
    assert first["counts"]["total"]["images"] == 24
    # An interrupted run: one episode without DONE. The rerun renders that one only.
    (plans.episode_dir(out_dir, "udem1-0001") / "DONE").unlink()
    assert cli.dataset(_argv(out_dir), validate=_no_check, generator=_fake("ok")) == 0
    assert rendered()[len(plan["episodes"]):] == ["rendering udem1-0001"]
    again = json.loads((out_dir / "manifest.json").read_text())
    assert again["labels_sha256_all"] == first["labels_sha256_all"]
    assert len(json.loads((out_dir / "timing.json").read_text())["runs"]) == 2


def test_cli_reports_the_generators_refusal(tmp_path, capsys):
    assert cli.dataset(_argv(tmp_path), validate=_no_check, generator=_fake("refuse")) == 2
    assert "the generator refused the plan: generate: option jpeg_quality must be 1..100" in capsys.readouterr().err


def test_cli_stops_the_generator_when_interrupted(tmp_path, capsys):
    import threading
    # SIGTERM to this process once the stand-in has finished its first episode and stalls: as a Ctrl-C would.
    def interrupt():
        for _ in range(200):
            if (tmp_path / "episodes" / "udem1-0000" / "DONE").exists():
                break
            threading.Event().wait(0.05)
        os.kill(os.getpid(), signal.SIGTERM)
    threading.Thread(target=interrupt, daemon=True).start()
    assert cli.dataset(_argv(tmp_path), validate=_no_check, generator=_fake("hang")) == 130
    assert "rerun the same command to continue" in capsys.readouterr().err
    pid = int((tmp_path / "fake.pid").read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # stopped and reaped
    assert plans.is_done(tmp_path, "udem1-0000") and not plans.is_done(tmp_path, "udem1-0001")
    assert len(json.loads((tmp_path / "timing.json").read_text())["runs"]) == 1  # its time counts toward the total


@pytest.mark.sim
@pytest.mark.skipif(not Path(SIM_PYTHON).exists() or not (REPO / "dolo" / "dataset" / "generate.py").exists(),
                    reason="needs the sim environment and the generator (dolo/dataset/generate.py)")
def test_cli_end_to_end_on_the_real_generator(tmp_path):
    """One map, one episode of three images through the real sim; the child stopped by its pid on a timeout."""
    out_dir = tmp_path / "set"
    argv = [sys.executable, "-m", "tools.cli", "dolo", "dataset", "-o", str(out_dir), "--maps", "udem1",
            "--images", "3", "--episode-images", "3", "--no-progress"]  # one map: nothing held out
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        output, _ = proc.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)  # its group: the CLI and the generator it started
        output, _ = proc.communicate(timeout=15)
        pytest.fail(f"dolo dataset did not finish in 240 s:\n{output[-3000:]}")
    assert proc.returncode == 0, output[-3000:]
    labels = plans.read_labels(out_dir, "udem1-0000")
    assert len(labels) == 3 and plans.is_done(out_dir, "udem1-0000")
    for label in labels:
        assert (W, H) == (label["width"], label["height"])
        for obj in label["objects"]:
            assert obj["distance_bin"] == bins.distance_bin(obj["distance_m"])
    doc = json.loads((out_dir / "manifest.json").read_text())
    assert doc["counts"]["total"]["images"] == 3
    assert (out_dir / "yolo" / "train" / "extra.jsonl").exists()
    # Rerunning the same command continues (nothing to do) and gives the same labels.
    again = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stdout + again.stderr
    assert json.loads((out_dir / "manifest.json").read_text())["labels_sha256_all"] == doc["labels_sha256_all"]
