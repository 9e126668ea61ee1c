"""Render the DOLO dataset a plan describes, in the sim's environment.

    .venv-sim/bin/python -m dolo.dataset.generate --plan PLAN.json

Writes, beside the plan, ``episodes/<id>/images/<k:06d>.jpg``, ``episodes/<id>/labels.jsonl``
(one JSON object per image) and ``episodes/<id>/DONE`` last. A rerun skips episodes
with DONE and redoes a partial one from scratch. stdout carries only one progress line
per image, ``{"progress": {"episode", "image", "images_done"}}``; logs go to stderr.
Errors a user can fix (bad plan, unknown map, no EGL) exit 2 with one line.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dolo.dataset import plan as plans
from dolo.dataset.plan import PlanError

EXIT_USAGE = 2
ID_PATTERN = re.compile(r"^[A-Za-z0-9_.-]+$")


@dataclass(frozen=True)
class Episode:
    id: str
    map: str
    seed: int
    images: int
    domain_rand: bool


@dataclass(frozen=True)
class Plan:
    seed: int
    jpeg_quality: int
    episodes: tuple[Episode, ...]


def load_plan(path: Path) -> Plan:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise PlanError(f"cannot read plan {path}: {err}") from None
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        raise PlanError(f"plan {path}: expected an object with an 'episodes' list")
    options = data.get("options") or {}
    quality = options.get("jpeg_quality", 95)
    if not isinstance(quality, int) or not 1 <= quality <= 100:
        raise PlanError(f"plan {path}: options.jpeg_quality must be an integer 1..100, not {quality!r}")
    episodes, seen = [], set()
    for i, ep in enumerate(data["episodes"]):
        try:
            e = Episode(id=str(ep["id"]), map=str(ep["map"]), seed=int(ep["seed"]), images=int(ep["images"]),
                        domain_rand=bool(ep.get("domain_rand", False)))
        except (KeyError, TypeError, ValueError) as err:
            raise PlanError(f"plan {path}: episode {i} needs id, map, seed, images ({err})") from None
        if not ID_PATTERN.match(e.id) or e.id in seen:
            raise PlanError(f"plan {path}: episode id {e.id!r} is not a unique name of letters, digits, _ . -")
        if e.images < 0:
            raise PlanError(f"plan {path}: episode {e.id} asks for {e.images} images")
        seen.add(e.id)
        episodes.append(e)
    return Plan(seed=int(data.get("seed", 0)), jpeg_quality=quality, episodes=tuple(episodes))


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


class Generator:
    """Episodes rendered in order, with one simulator per map (and one more for its domain-randomised
    episodes: the flag is fixed when a simulator is made) kept across that map's episodes. Each episode
    starts with ``seed`` and ``reset``, which redraw everything random about the sim (lighting, colours,
    textures, camera, optional objects) from the episode's seed, and the scene's own objects are out of
    the simulator at that moment, so an episode renders the same on a fresh or a reused simulator."""

    def __init__(self, plan: Plan, out_dir: Path, progress):
        self.plan, self.out_dir, self.progress = plan, out_dir, progress
        self.images_done = 0
        self._sims: dict[tuple[str, bool], tuple] = {}

    def sim_for(self, ep: Episode):
        from dolo.dataset.idrender import IdRenderer
        from dolo.dataset.scenes import SceneSampler
        from services.sim import simulator as simmod

        key = (ep.map, ep.domain_rand)
        if key not in self._sims:
            for old in [k for k in self._sims if k[0] != ep.map]:  # one map's simulators alive at a time
                _close(self._sims.pop(old)[0])
            try:
                sim = simmod.make_simulator(ep.map, width=640, height=480, frame_rate=30, seed=0,
                                            domain_rand=ep.domain_rand)
            except simmod.SimSetupError:
                raise
            except Exception as err:  # e.g. a map without drivable tiles: the simulator's reset refuses it
                raise simmod.SimSetupError(f"map {ep.map} cannot be simulated: {err}") from err
            self._sims[key] = (sim, SceneSampler(sim), IdRenderer(sim))
        return self._sims[key]

    def run(self) -> None:
        todo = []
        for ep in self.plan.episodes:
            if plans.is_done(self.out_dir, ep.id):
                self.images_done += ep.images
            else:
                todo.append(ep)
        # Grouped by map (first appearance order) so a map's simulators start once.
        order = {m: i for i, m in reversed(list(enumerate(ep.map for ep in todo)))}
        todo.sort(key=lambda ep: order[ep.map])
        log(f"dolo generate: {len(todo)} episodes to render, {self.images_done} images already done")
        t0, made = time.monotonic(), 0
        for ep in todo:
            made += self.episode(ep)
        dt = time.monotonic() - t0
        if made:
            log(f"dolo generate: {made} images in {dt:.1f} s ({made / dt:.2f} images/s)")
        for sim, *_ in self._sims.values():
            _close(sim)

    def episode(self, ep: Episode) -> int:
        import cv2

        from dolo.dataset import labels as lab

        out = plans.episode_dir(self.out_dir, ep.id)
        if out.exists():
            shutil.rmtree(out)  # a partial episode from an interrupted run: redo it whole
        (out / "images").mkdir(parents=True)
        sim, sampler, renderer = self.sim_for(ep)
        _identity_modelview(sim)
        sim.seed(ep.seed)
        sim.reset()  # lighting, colours and the camera of domain randomisation, per episode
        cam = lab.camera_model(sim)
        info = lab.camera_info(cam)
        rng = np.random.default_rng(np.random.SeedSequence([ep.seed, _stable_hash(ep.map)]))
        lines = []
        for k in range(ep.images):
            scene = sampler.sample(rng)
            if scene.kind == "empty":
                scene = self._empty(sampler, renderer, rng, scene)
            sampler.apply(scene)
            try:
                img = sim.render_obs()
                objects, negatives = lab.label_frame(sim, renderer, sampler.targets(scene), cam)
                if lab.stop_line_in_view(cam, lab.render_pos(sim), float(sim.cur_angle), sampler.approaches):
                    negatives = ["stop_line"] + negatives
            finally:
                sampler.clear(scene)
            name = f"images/{k:06d}.jpg"
            if not cv2.imwrite(str(out / name), np.ascontiguousarray(img[:, :, ::-1]),
                               [cv2.IMWRITE_JPEG_QUALITY, self.plan.jpeg_quality]):
                raise OSError(f"cannot write {out / name}")
            lines.append(json.dumps({
                "image": name, "episode": ep.id, "map": ep.map, "frame": k, "width": cam.width,
                "height": cam.height, "domain_rand": ep.domain_rand, "scene": _scene_tag(scene.kind, objects),
                "negatives": negatives, "camera": info, "objects": objects}, sort_keys=False))
            self.images_done += 1
            self.progress({"progress": {"episode": ep.id, "image": k, "images_done": self.images_done}})
        tmp = out / "labels.jsonl.tmp"
        tmp.write_text("".join(line + "\n" for line in lines))
        os.replace(tmp, plans.labels_path(self.out_dir, ep.id))
        done = out / "DONE.tmp"
        done.write_text(json.dumps({"images": ep.images}) + "\n")
        os.replace(done, plans.done_path(self.out_dir, ep.id))
        return ep.images

    def _empty(self, sampler, renderer, rng, scene, tries: int = 8):
        """An empty scene is only empty if no map duckie or duckiebot shows: try a few poses."""
        for _ in range(tries):
            targets = sampler.targets(scene)
            sampler.apply(scene)
            try:
                ids = renderer.ids([t.obj for t in targets])
            finally:
                sampler.clear(scene)
            if not ids.any():
                return scene
            scene = sampler.sample(rng, "empty")
        return scene


def _identity_modelview(sim) -> None:
    """Simulator.reset sets its light's position through glLightfv, which OpenGL transforms by the
    modelview matrix current at that moment: whatever the last render (of any simulator: they share
    one context) left there. Loading the identity first makes an episode's lighting the same whatever
    ran before it."""
    from pyglet import gl

    sim.shadow_window.switch_to()
    gl.glMatrixMode(gl.GL_MODELVIEW)
    gl.glLoadIdentity()


def _scene_tag(kind: str, objects: list[dict]) -> str:
    """The placement's name, unless an 'empty' frame shows a map object after all."""
    shown = {o["class"] for o in objects if o["box"] is not None}
    if kind not in ("empty", "negative") or not shown:
        return kind
    if shown == {"duckie"}:
        return "duckie"
    return "mixed" if len(shown) > 1 else "markerless"


def _stable_hash(text: str) -> int:
    """A hash that does not change between runs (Python's str hash is salted)."""
    value = 0
    for ch in text.encode():
        value = (value * 131 + ch) % (2**31 - 1)
    return value


def _close(sim) -> None:
    try:
        sim.close()
    except Exception:  # closing is best effort: the process ends soon anyway
        pass


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dolo.dataset.generate", description=__doc__.splitlines()[0])
    parser.add_argument("--plan", required=True, type=Path, help="PLAN.json; output goes beside it")
    args = parser.parse_args(argv)
    # Only progress lines on stdout: anything else that writes to fd 1 (libraries, Mesa) goes to stderr.
    progress_out = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr

    def progress(obj):
        progress_out.write(json.dumps(obj) + "\n")

    try:
        plan = load_plan(args.plan)
        from services.sim import simulator as simmod

        for m in sorted({ep.map for ep in plan.episodes}):
            simmod.resolve_map(m)
        Generator(plan, args.plan.resolve().parent, progress).run()
    except PlanError as err:
        print(f"dolo generate: {err}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as err:
        if type(err).__name__ == "SimSetupError":
            print(f"dolo generate: {err}", file=sys.stderr)
            return EXIT_USAGE
        raise
    finally:
        progress_out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
