"""The dataset's plan (which episodes, on which maps, with which seeds) and where each file lies.

The plan is the one thing the generator (in the sim's environment) reads: `DIR/plan.json`.
It is a pure function of the arguments, so the same command gives the same plan, and a
rerun into the same folder can check that it continues the same dataset rather than
mixing two.
"""

from __future__ import annotations

import hashlib
import json
import random
from pathlib import Path
from typing import Iterator, Sequence

# The six maps of the paper's Table I.
PAPER_MAPS = ("ETH_large_intersect", "ETH_small_intersect", "loop_dyn_duckiebots", "loop_obstacles",
              "regress_4way_adam", "udem1")
DEFAULT_OPTIONS = {"jpeg_quality": 95, "colour_mask_labels": False}


class PlanError(ValueError):
    """A plan that cannot be made, or a folder that holds a different one; the text says which."""


def episode_seed(seed: int, map_name: str, index: int) -> int:
    """A seed for one episode from the dataset seed, its map and its index: stable across Python
    versions and runs (hashlib, not hash()), and different for every (map, index)."""
    digest = hashlib.sha256(f"dolo:{seed}:{map_name}:{index}".encode()).digest()
    return int.from_bytes(digest[:4], "big") & 0x7FFFFFFF


def _shares(total: int, parts: int) -> list[int]:
    """``total`` split into ``parts`` near-equal whole numbers, the larger ones first."""
    base, extra = divmod(total, parts)
    return [base + (1 if i < extra else 0) for i in range(parts)]


def make_plan(maps: Sequence[str], images: int, seed: int = 0, episode_images: int = 30,
              domain_rand_share: float = 0.25, colour_mask_labels: bool = False, jpeg_quality: int = 95) -> dict:
    """Spread ``images`` over ``maps`` equally, each map's share over episodes of ``episode_images``
    (the last one shorter), and turn on domain randomisation in about ``domain_rand_share`` of each
    map's episodes (chosen by the seed, so it is spread over the map rather than its last episodes)."""
    if not maps:
        raise PlanError("no maps given")
    if len(set(maps)) != len(maps):
        raise PlanError(f"a map is named twice: {', '.join(maps)}")
    if images < len(maps):
        raise PlanError(f"--images {images} is fewer than one image per map ({len(maps)} maps)")
    if episode_images < 1:
        raise PlanError(f"--episode-images must be at least 1, not {episode_images}")
    if not 0.0 <= domain_rand_share <= 1.0:
        raise PlanError(f"--domain-rand-share must be between 0 and 1, not {domain_rand_share}")
    episodes = []
    for map_name, map_images in zip(maps, _shares(images, len(maps))):
        count = -(-map_images // episode_images)  # ceiling
        sizes = _shares(map_images, count)
        rng = random.Random(episode_seed(seed, map_name, -1))
        randomised = set(rng.sample(range(count), round(domain_rand_share * count)))
        for index, size in enumerate(sizes):
            episodes.append({"id": f"{map_name}-{index:04d}", "map": map_name,
                             "seed": episode_seed(seed, map_name, index), "images": size,
                             "domain_rand": index in randomised})
    options = dict(DEFAULT_OPTIONS, jpeg_quality=int(jpeg_quality), colour_mask_labels=bool(colour_mask_labels))
    return {"seed": int(seed), "options": options, "episodes": episodes}


def plan_maps(plan: dict) -> list[str]:
    """The plan's maps in the order they first appear."""
    return list(dict.fromkeys(e["map"] for e in plan["episodes"]))


def describe_difference(old: dict, new: dict) -> str:
    """What differs between two plans, in words a person acts on (the first few differences)."""
    notes = []
    if old.get("seed") != new.get("seed"):
        notes.append(f"seed {old.get('seed')} there, {new.get('seed')} now")
    for key in sorted(set(old.get("options", {})) | set(new.get("options", {}))):
        a, b = old.get("options", {}).get(key), new.get("options", {}).get(key)
        if a != b:
            notes.append(f"{key} {a} there, {b} now")
    if plan_maps(old) != plan_maps(new):
        notes.append(f"maps {','.join(plan_maps(old))} there, {','.join(plan_maps(new))} now")
    total_old = sum(e["images"] for e in old.get("episodes", []))
    total_new = sum(e["images"] for e in new.get("episodes", []))
    if total_old != total_new:
        notes.append(f"{total_old} images there, {total_new} now")
    if not notes:
        notes.append("the episodes differ (--episode-images or --domain-rand-share)")
    return "; ".join(notes[:4])


def write_plan(out_dir: Path, plan: dict) -> Path:
    """Write DIR/plan.json, or check that the one there is the same plan; PlanError if it is not."""
    path = Path(out_dir) / "plan.json"
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise PlanError(f"{path} is not valid JSON ({err}); remove it or choose another -o folder") from err
        if old != plan:
            raise PlanError(f"{out_dir} holds a different dataset ({describe_difference(old, plan)}); rerun with "
                            f"the same arguments to continue it, or choose another -o folder")
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(plan, indent=1) + "\n")
    tmp.replace(path)  # never a half-written plan for the generator to read
    return path


def read_plan(out_dir: Path) -> dict:
    return json.loads((Path(out_dir) / "plan.json").read_text())


# The layout the generator writes (agreed with it; see dolo/dataset/generate.py).

def episode_dir(out_dir: Path, episode_id: str) -> Path:
    return Path(out_dir) / "episodes" / episode_id


def labels_path(out_dir: Path, episode_id: str) -> Path:
    return episode_dir(out_dir, episode_id) / "labels.jsonl"


def done_path(out_dir: Path, episode_id: str) -> Path:
    """Written last, when the episode is complete: a rerun skips an episode that has it."""
    return episode_dir(out_dir, episode_id) / "DONE"


def is_done(out_dir: Path, episode_id: str) -> bool:
    return done_path(out_dir, episode_id).exists()


def read_labels(out_dir: Path, episode_id: str) -> list[dict]:
    """One episode's label lines, in frame order."""
    lines = labels_path(out_dir, episode_id).read_text().splitlines()
    return [json.loads(line) for line in lines if line.strip()]


def iter_labels(out_dir: Path, plan: dict, episode_ids: Sequence[str] | None = None) -> Iterator[dict]:
    """Every label line of the plan's (or the given) episodes, in plan order."""
    wanted = None if episode_ids is None else set(episode_ids)
    for episode in plan["episodes"]:
        if wanted is None or episode["id"] in wanted:
            yield from read_labels(out_dir, episode["id"])
