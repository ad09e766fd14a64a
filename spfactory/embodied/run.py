"""`spfactory eval-embodied RECIPE`: N embodied place episodes in parallel processes, a report.

Episode i is drawn from the recipe seed and i alone (scene i mod scenes, the object held, the
start pose), so a re-run gives the same episodes whatever the number of workers. The scenes are
procedural rooms / homes, or those of a render-sim scene source (`scenes.source`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import imageio_ffmpeg
import numpy as np
from PIL import Image

from spfactory.core.executors import cores_per_worker, spawn_context, use_cores
from spfactory.core.recipe import RecipeError
from spfactory.embodied.env import StretchEnv, StretchKinematics
from spfactory.embodied.policy import (
    INCORRECT_SP,
    NAVIGATION,
    PLACE,
    EpisodeResult,
    PlacePolicy,
    Predictor,
)
from spfactory.embodied.predictors import make_predictor
from spfactory.embodied.recipe import EmbodiedRecipe, scene_ids, scene_source
from spfactory.sim.catalog import OBJECT_CATEGORIES
from spfactory.sim.rooms.generate import generate_scene
from spfactory.sim.rooms.homes import generate_home
from spfactory.sim.scene import ObjectSpec, SceneSpec
from spfactory.sim.scenes.sources import SceneLoadError

FAILURES = (NAVIGATION, PLACE, INCORRECT_SP)
SHARES = ("render", "physics")  # the rest of an episode's time: scene build, policy, predictor


# --- one episode -------------------------------------------------------------------------------

# one of each per worker process: loading the URDF takes ~0.5 s, a checkpoint longer
_kinematics: StretchKinematics | None = None
_predictors: dict[str, Predictor] = {}


def scene_spec(recipe: EmbodiedRecipe, index: int) -> SceneSpec:
    """Episode `index`'s scene; raises SceneLoadError when the source cannot build it."""
    s = recipe.scenes
    if s.source is not None:
        ids = scene_ids(recipe)
        return scene_source(recipe).scene(ids[index % len(ids)])
    scene_id = f"{s.prefix}-{index % s.count:04d}"
    categories = tuple(recipe.categories)
    if s.rooms == 1:
        return generate_scene(scene_id, recipe.seed, num_objects=s.objects_per_scene, categories=categories)
    return generate_home(scene_id, recipe.seed, num_objects=s.objects_per_scene, categories=categories, rooms=s.rooms)


def _movable(spec: SceneSpec, obj: ObjectSpec) -> SceneSpec:
    """The scene with the held object dynamic: loaded scenes keep their objects static (mass None);
    the robot's gets its category's mean mass."""
    if obj.mass_kg is not None:
        return spec
    mass = float(np.mean(OBJECT_CATEGORIES[obj.category].mass_kg))
    objects = tuple(dataclasses.replace(o, mass_kg=mass) if o is obj else o for o in spec.objects)
    return dataclasses.replace(spec, objects=objects)


def predictor(recipe: EmbodiedRecipe) -> Predictor:
    """The recipe's SP predictor, built once per process; RecipeError when it cannot be built
    (a missing checkpoint, a VLM without an endpoint)."""
    from spfactory.eval.methods import EvalError
    from spfactory.model import ModelError

    key = recipe.predictor.model_dump_json()
    if key not in _predictors:
        try:
            _predictors[key] = make_predictor(recipe.predictor)
        except (EvalError, ModelError, OSError) as err:
            raise RecipeError(f"predictor ({recipe.predictor.method}): {err}") from None
    return _predictors[key]


def run_episode(recipe: EmbodiedRecipe, index: int, record: bool = False) -> dict:
    """One episode as a report row (with `frames` when recorded); a fault becomes a failure row."""
    global _kinematics
    start = time.perf_counter()
    row = {"episode": index, "scene": None, "category": None}
    try:
        spec = scene_spec(recipe, index)
        row["scene"] = spec.scene_id
        rng = np.random.default_rng([recipe.seed, index])
        held = [o for o in spec.objects if o.category in recipe.categories]
        if not held:
            raise ValueError(f"scene {spec.scene_id} has no object of the recipe's categories")
        obj = held[int(rng.integers(len(held)))]
        row["category"] = obj.category
        spec = _movable(spec, obj)
        _kinematics = _kinematics or StretchKinematics()
        env = StretchEnv(spec, obj.id, recipe.env, _kinematics)
        x, y = env.grid.random_navigable_point(rng)
        env.reset(x, y, float(rng.uniform(-np.pi, np.pi)))
        policy = PlacePolicy(env, predictor(recipe), recipe.policy, record)
        result = policy.run()
        row.update({f"{k}_seconds": round(v, 3) for k, v in env.timings.items()}, renders=env.renders)
        env.world.close()
    except SceneLoadError as err:  # the source could not build the scene: a broken mesh file, no floor, ...
        result = EpisodeResult(False, NAVIGATION, f"scene not loaded: {err}", 0, 0.0)
    except Exception as err:  # a scene that cannot be built still gives a classified row
        result = EpisodeResult(False, NAVIGATION, f"setup error: {type(err).__name__}: {err}", 0, 0.0)
    row.update(
        success=result.success,
        failure=result.failure,
        reason=result.reason,
        steps=result.steps,
        seconds=round(time.perf_counter() - start, 2),
    )
    if record:
        row["frames"] = result.frames
    return row


def _worker(args: tuple[str, int]) -> dict:
    """One episode in a worker process, handed the recipe as JSON (its component unions are built at
    run time, so their models do not pickle)."""
    text, index = args
    recipe = EmbodiedRecipe.model_validate_json(text)
    return run_episode(recipe, index, record=index < recipe.videos)


# --- the run -----------------------------------------------------------------------------------


def evaluate_embodied(recipe: EmbodiedRecipe) -> dict:
    """Run every episode, write report.json, report.md and videos; returns the summary."""
    predictor(recipe)  # one that cannot be built stops the run here, before any episode
    out = Path(recipe.output)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(recipe.model_dump_json(), i) for i in range(recipe.episodes)]
    start = time.perf_counter()
    if recipe.workers == 1:
        rows = [_worker(job) for job in jobs]
    else:  # spawn: SAPIEN's renderer does not survive a fork
        workers = min(recipe.workers, len(jobs))
        context = spawn_context(one_worker="workers: 1")
        # each worker its share of the cores: a model predictor's torch threads would crowd the others out
        with context.Pool(workers, initializer=use_cores, initargs=(cores_per_worker(workers),)) as pool:
            rows = pool.map(_worker, jobs, chunksize=1)
    seconds = time.perf_counter() - start
    for row in rows:
        frames = row.pop("frames", None)
        if frames:
            row["videos"] = write_videos(frames, out / f"episode-{row['episode']:03d}")
    summary = summarise(rows, seconds)
    report = {"recipe": recipe.model_dump(), "summary": summary, "episodes": rows}
    (out / "report.json").write_text(json.dumps(report, indent=2))
    (out / "report.md").write_text(markdown(recipe, summary, rows))
    return summary


def summarise(rows: list[dict], seconds: float) -> dict:
    n = len(rows)
    steps = [r["steps"] for r in rows]
    total = sum(r["seconds"] for r in rows)
    return {
        "episodes": n,
        "success_rate": sum(r["success"] for r in rows) / n,
        "failures": {f: sum(r["failure"] == f for r in rows) / n for f in FAILURES},
        "mean_steps": float(np.mean(steps)),
        "steps_per_second": sum(steps) / max(total, 1e-9),
        "time_share": {k: sum(r.get(f"{k}_seconds", 0.0) for r in rows) / max(total, 1e-9) for k in SHARES},
        "seconds": round(seconds, 1),
    }


def markdown(recipe: EmbodiedRecipe, summary: dict, rows: list[dict]) -> str:
    f = summary["failures"]
    lines = [
        f"# {recipe.name}: embodied placement (SP predictor: {recipe.predictor.method})",
        "",
        f"{summary['episodes']} episodes in {summary['seconds']} s; mean {summary['mean_steps']:.0f} steps per "
        f"episode, {summary['steps_per_second']:.1f} steps/s per process ("
        + ", ".join(f"{k} {v:.0%}" for k, v in summary["time_share"].items())
        + " of the time; the rest: scene building, policy and SP predictor).",
        "",
        "| success | navigation failure | place failure | incorrect SP |",
        "|---|---|---|---|",
        f"| {summary['success_rate']:.0%} | {f[NAVIGATION]:.0%} | {f[PLACE]:.0%} | {f[INCORRECT_SP]:.0%} |",
        "",
        "| episode | scene | category | result | steps | seconds | reason |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        result = "success" if r["success"] else r["failure"]
        video = "".join(f" [{Path(v).suffix[1:]}]({Path(v).name})" for v in r.get("videos", []))
        lines.append(
            f"| {r['episode']}{video} | {r['scene']} | {r['category']} | {result} | {r['steps']} | {r['seconds']} "
            f"| {r['reason']} |"
        )
    return "\n".join(lines) + "\n"


def write_videos(frames: list[tuple[np.ndarray, np.ndarray]], stem: Path, max_gif_frames: int = 200) -> list[str]:
    """The head camera beside the top-down SP map: `<stem>.mp4` with every frame (H.264, 10 fps)
    and `<stem>.gif` with every k-th when long (GIFs show inline in Markdown viewers)."""
    pictures = [_side_by_side(rgb, sp_map) for rgb, sp_map in frames]
    mp4 = stem.with_suffix(".mp4")
    h, w = pictures[0].shape[:2]
    writer = imageio_ffmpeg.write_frames(
        str(mp4), (w + w % 2, h + h % 2), fps=10, codec="libx264", pix_fmt_out="yuv420p", macro_block_size=1
    )
    writer.send(None)  # start the encoder
    for picture in pictures:  # H.264 with yuv420p wants even sides
        writer.send(np.ascontiguousarray(np.pad(picture, ((0, h % 2), (0, w % 2), (0, 0)))))
    writer.close()
    stride = max(1, int(np.ceil(len(pictures) / max_gif_frames)))
    gif = stem.with_suffix(".gif")
    shown = [Image.fromarray(p) for p in pictures[::stride] + pictures[-1:]]
    shown[0].save(gif, save_all=True, append_images=shown[1:], duration=150, loop=0)
    return [str(mp4), str(gif)]


def _side_by_side(rgb: np.ndarray, sp_map: np.ndarray) -> np.ndarray:
    h = rgb.shape[0]
    width = max(1, round(sp_map.shape[1] * h / sp_map.shape[0]))
    side = np.asarray(Image.fromarray(sp_map).resize((width, h), Image.NEAREST))
    return np.concatenate([rgb, side], axis=1)
