"""Train / val / test splits that do not leak: by episode, and one map held out entirely.

Neighbouring frames of one episode are near-identical, so a split by frame puts the
same view on both sides (the paper's public code did, and its figures are optimistic
for that alone). Here every episode goes whole to one split, and every episode of the
held-out map goes to `test_map`, a cross-map test the training never saw a tile of.
"""

from __future__ import annotations

import json
import random
from pathlib import Path
from typing import Optional

from dolo.dataset.plan import PlanError, episode_seed, plan_maps

SPLITS = ("train", "val", "test", "test_map")
FRACTIONS = (0.70, 0.15, 0.15)  # train, val, test of each map that is not held out
# A loop with its own duckiebots: its tiles (straights, curves) are all in the other five maps, so it tests a
# new layout and new scenery rather than a tile kind the training lacked.
DEFAULT_HOLD_OUT = "loop_dyn_duckiebots"


def default_hold_out(maps: list[str]) -> Optional[str]:
    """DEFAULT_HOLD_OUT when the dataset has it; else the last map named, if there are two or more; else none."""
    if DEFAULT_HOLD_OUT in maps:
        return DEFAULT_HOLD_OUT
    return maps[-1] if len(maps) >= 2 else None


def _counts(n: int, fractions=FRACTIONS) -> tuple[int, int, int]:
    """Episodes for train, val, test out of n: val and test get one each as soon as there are three,
    so a small dataset still has something to validate and test on."""
    if n < 3:
        return n, 0, 0
    val = max(1, round(n * fractions[1]))
    test = max(1, round(n * fractions[2]))
    return n - val - test, val, test


def _cut(episodes: list[dict], rng: random.Random) -> tuple[list[str], list[str], list[str]]:
    """One map's episodes cut into train, val, test (sizes from _counts), the domain-randomised ones spread
    over the three in proportion (at least one each where there are three or more), the rest shuffled."""
    train_n, val_n, test_n = _counts(len(episodes))
    randomised = [e["id"] for e in episodes if e.get("domain_rand")]
    plain = [e["id"] for e in episodes if not e.get("domain_rand")]
    rng.shuffle(randomised)
    rng.shuffle(plain)
    share = len(randomised) / len(episodes) if episodes else 0.0
    r_val, r_test = _counts(len(randomised))[1:]
    # No more randomised episodes in val or test than those splits hold, nor a share far above the map's.
    r_val, r_test = min(r_val, val_n, max(1, round(share * val_n))), min(r_test, test_n, max(1, round(share * test_n)))
    r_train = len(randomised) - r_val - r_test
    p_val = min(max(0, val_n - r_val), len(plain))
    p_test = min(max(0, test_n - r_test), len(plain) - p_val)
    # Every episode exactly once, whatever the counts: the plain ones fill val and test, the rest train.
    val = randomised[r_train:r_train + r_val] + plain[:p_val]
    test = randomised[r_train + r_val:] + plain[p_val:p_val + p_test]
    train = randomised[:r_train] + plain[p_val + p_test:]
    return train, val, test


def make_splits(plan: dict, hold_out_map: Optional[str] = DEFAULT_HOLD_OUT, seed: Optional[int] = None) -> dict:
    """{"train": [ids], "val": [...], "test": [...], "test_map": [...]} from the plan's episodes.

    Each map's episodes are shuffled by the seed and cut 70/15/15, so every split holds every
    training map and about the same share of domain-randomised episodes; ``hold_out_map`` (None: no map
    held out) must be one of the plan's maps."""
    seed = plan["seed"] if seed is None else seed
    maps = plan_maps(plan)
    if hold_out_map is not None and hold_out_map not in maps:
        raise PlanError(f"--hold-out-map {hold_out_map} is not one of this dataset's maps ({', '.join(maps)})")
    if hold_out_map is not None and len(maps) < 2:
        raise PlanError(f"holding out {hold_out_map}, the only map, leaves nothing to train on; "
                        "add maps or pass --hold-out-map none")
    splits: dict[str, list[str]] = {name: [] for name in SPLITS}
    for map_name in maps:
        episodes = [e for e in plan["episodes"] if e["map"] == map_name]
        if map_name == hold_out_map:
            splits["test_map"] += [e["id"] for e in episodes]
            continue
        train, val, test = _cut(episodes, random.Random(episode_seed(seed, map_name, -2)))
        splits["train"] += train
        splits["val"] += val
        splits["test"] += test
    order = {e["id"]: i for i, e in enumerate(plan["episodes"])}
    return {name: sorted(ids, key=order.__getitem__) for name, ids in splits.items()}


def split_of(splits: dict) -> dict[str, str]:
    """Episode id -> its split; an episode in two splits is a bug, so it raises."""
    owner: dict[str, str] = {}
    for name, ids in splits.items():
        for episode_id in ids:
            if episode_id in owner:
                raise AssertionError(f"episode {episode_id} is in both {owner[episode_id]} and {name}")
            owner[episode_id] = name
    return owner


def write_splits(out_dir: Path, plan: dict, splits: dict, hold_out_map: Optional[str]) -> Path:
    """DIR/splits.json: the episodes of each split, their maps and image counts, and how they were cut."""
    split_of(splits)  # checks that no episode is in two
    by_id = {e["id"]: e for e in plan["episodes"]}
    summary = {name: {"episodes": len(ids), "images": sum(by_id[i]["images"] for i in ids),
                      "maps": sorted({by_id[i]["map"] for i in ids})} for name, ids in splits.items()}
    doc = {"seed": plan["seed"], "hold_out_map": hold_out_map, "fractions": dict(zip(SPLITS[:3], FRACTIONS)),
           "by": "episode (each episode whole in one split); the held-out map's episodes all in test_map",
           "summary": summary, "splits": splits}
    path = Path(out_dir) / "splits.json"
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path
