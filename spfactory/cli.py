"""The `spfactory` command line."""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import typer
import yaml

from spfactory.core.errors import UserError

app = typer.Typer(
    help="spfactory: Semantic Placement datasets: paired views rendered in SAPIEN (render-sim) and "
    "real images with objects detected, segmented and inpainted away (build).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

RecipeArg = Annotated[Path, typer.Argument(help="recipe YAML file, e.g. recipes/sim-demo.yaml", show_default=False)]
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="override a recipe key, e.g. --set seed=3 --set stages.render_views.width=640 (list items by index or by name)",
    ),
]
ExecutorOption = Annotated[
    str | None,
    typer.Option(
        "--executor",
        help="local or ray (shorthand for --set executor.kind=...; a cluster address: --set executor.address=auto)",
    ),
]
OverwriteOption = Annotated[
    bool,
    typer.Option(
        "--overwrite",
        help="delete an output folder made by spfactory (another recipe or version) and start again; "
        "never a folder spfactory did not make, nor one a run is writing",
    ),
]


def _fail(message: str, code: int = 2) -> None:
    typer.echo(f"spfactory: {message}", err=True)
    raise typer.Exit(code)


def command(
    group: typer.Typer,
    name: str | None = None,
    *,
    os_error: str = "cannot read or write: {strerror}: {filename}",
    also_user_errors: tuple[type[Exception], ...] = (),
) -> Callable[[Callable], Callable]:
    """`group.command(name)`, where a user error (`UserError`, and `also_user_errors`: what the modules a
    command runs raise with a message for the user) ends the command with its message and exit code 2,
    never a traceback, and an OSError (a folder it cannot write, a full disk, a port in use) with
    `os_error`, formatted with the error's `strerror` and `filename` and the command's arguments."""

    def decorator(function: Callable) -> Callable:
        @functools.wraps(function)
        def run(**arguments):
            try:
                return function(**arguments)
            except (UserError, *also_user_errors) as error:
                _fail(str(error))
            except OSError as error:
                _fail(os_error.format(strerror=error.strerror, filename=error.filename, **arguments))

        return group.command(name)(run)

    return decorator


def _dataset_command(name: str, simulator: bool, doc: str) -> None:
    """`render-sim` (simulator sources) and `build` (every other source): the same run of a dataset recipe."""

    def dataset_command(
        recipe: RecipeArg, set_: SetOption = None, executor: ExecutorOption = None, overwrite: OverwriteOption = False
    ) -> None:
        _run_dataset_recipe(recipe, set_, executor, overwrite, simulator)

    dataset_command.__doc__ = doc
    command(
        app,
        name,
        os_error="cannot write the output: {strerror}: {filename} (choose another `output`, or fix its permissions)",
    )(dataset_command)


def _run_dataset_recipe(
    recipe_path: Path, overrides: list[str] | None, executor: str | None, overwrite: bool, simulator: bool
) -> None:
    from spfactory.core.recipe import load_recipe
    from spfactory.core.registry import lookup
    from spfactory.core.run import run_recipe

    overrides = [*(overrides or []), *([f"executor.kind={executor}"] if executor else [])]
    recipe = load_recipe(recipe_path, overrides)
    is_sim = lookup("source", recipe.source.kind).simulator
    if simulator != is_sim:
        other = "render-sim" if is_sim else "build"
        _fail(
            f"{recipe_path} is a {'simulator' if is_sim else 'non-simulator'} recipe: run `spfactory {other} {recipe_path}`"
        )
    if simulator:
        from spfactory.sim.render.device import check_render_device

        check_render_device()
    stats = run_recipe(recipe, overwrite=overwrite, progress=True)
    out = Path(recipe.output)
    already = " (all tasks were already complete)" if stats["tasks"]["ran"] == 0 else ""
    typer.echo(
        f"{stats['samples']} samples in {out / 'shards'}{already}; {stats['rejected']} rejected: {out / 'rejects.jsonl'}"
    )
    if stats["samples"]:
        typer.echo(f"look at them with: spfactory show {out}")
    if stats["tasks"]["failed"]:
        _fail(
            f"{stats['tasks']['failed']} tasks failed: their worker process died in every attempt (the reasons are "
            f"in {out / 'rejects.jsonl'}, stage 'worker'); run the same command again to retry them",
            code=1,
        )


_dataset_command(
    "render-sim",
    simulator=True,
    doc="""Render paired Semantic Placement views of simulated rooms in SAPIEN into shards.

    Re-running the same recipe resumes: finished shards are kept, the rest is redone.""",
)
_dataset_command(
    "build",
    simulator=False,
    doc="""Run a dataset recipe (image sources and stages) into shards.

    Re-running the same recipe resumes: finished shards are kept, the rest is redone.""",
)


@command(app, os_error="cannot write the query output: {strerror}: {filename} (choose another --out)")
def query(
    recipe: RecipeArg,
    out: Annotated[
        Path,
        typer.Option(
            help="folder to write the parquet parts to (laion_parquet reads it as `path`)", show_default=False
        ),
    ],
    set_: SetOption = None,
    executor: ExecutorOption = None,
    overwrite: OverwriteOption = False,
) -> None:
    """Run a laion_parquet recipe's query alone (caption queries and/or kNN) into parquet parts, each URL
    once: url, caption, width, height, similarity, origin_file, origin_row. Build from them many times
    with --set source.path=OUT --set source.knn=null (every row of a query's output is taken).

    Re-running the same command resumes: finished tasks are kept."""
    from spfactory.core.recipe import load_recipe
    from spfactory.photos.query import run_query

    overrides = [*(set_ or []), *([f"executor.kind={executor}"] if executor else [])]
    summary = run_query(load_recipe(recipe, overrides), out, overwrite=overwrite)
    typer.echo(
        f"{summary['selected']} rows selected ({summary['duplicates']} duplicate URLs removed) from "
        f"{summary['rows_scanned']} rows in {summary['pieces']} pieces: {out} ({len(summary['parts'])} parts); "
        f"{summary['rejected']} rejected: {out / 'rejects.jsonl'}"
    )


@command(app)
def validate(recipe: RecipeArg, set_: SetOption = None) -> None:
    """Check a recipe (dataset, train, eval, embodied or calibrate) against its schema in schemas/ and print it with all
    defaults filled in."""
    resolved = _load_any_recipe(recipe, set_ or [])
    typer.echo(json.dumps(resolved.model_dump(mode="json"), indent=2))
    typer.echo(f"{recipe}: valid", err=True)


def _load_any_recipe(path: Path, overrides: list[str]):
    """A dataset recipe, or a train recipe (it has `steps`), an eval recipe (`methods`), an
    embodied one (`episodes`) or a calibration one (`model.checkpoint`: a trained model to calibrate)."""
    try:
        keys = yaml.safe_load(path.read_text()) if path.is_file() else None
    except yaml.YAMLError:
        keys = None  # load_recipe says what is wrong with the file
    if isinstance(keys, dict) and "steps" in keys:
        from spfactory.train.recipe import load_train_recipe

        return load_train_recipe(path, overrides)
    if isinstance(keys, dict) and "methods" in keys:
        from spfactory.eval.recipe import load_eval_recipe

        return load_eval_recipe(path, overrides)
    if isinstance(keys, dict) and "episodes" in keys:
        from spfactory.embodied.recipe import load_embodied_recipe

        return load_embodied_recipe(path, overrides)
    if isinstance(keys, dict) and isinstance(keys.get("model"), dict) and "checkpoint" in keys["model"]:
        from spfactory.eval.calibrate import load_calibrate_recipe

        return load_calibrate_recipe(path, overrides)
    from spfactory.core.recipe import load_recipe

    return load_recipe(path, overrides)


@command(app)
def schema(
    folder: Annotated[Path, typer.Option(help="where to write the schemas")] = Path("schemas"),
) -> None:
    """Regenerate schemas/recipe.schema.json and schemas/sample.schema.json from the code."""
    from spfactory.schemas import write_schemas

    for path in write_schemas(folder):
        typer.echo(f"wrote {path}")


@command(
    app, os_error="cannot write the gallery: {strerror}: {filename}", also_user_errors=(FileNotFoundError, ValueError)
)
def show(
    output: Annotated[Path, typer.Argument(help="a run's output folder (the recipe's `output`)", show_default=False)],
    split: Annotated[str | None, typer.Option(help="only this split (train, val); default all")] = None,
    count: Annotated[int, typer.Option(min=1, help="how many samples to show")] = 24,
    seed: Annotated[int, typer.Option(help="which samples: a random pick with this seed")] = 0,
) -> None:
    """Make a gallery of samples with their target and receptacle masks overlaid (PNG + HTML)."""
    from spfactory.show import make_gallery

    sheet, page = make_gallery(output, split=split, count=count, seed=seed)
    typer.echo(f"contact sheet: {sheet}\nHTML gallery:  {page}")


@command(app, "export-coco", also_user_errors=(FileNotFoundError, ValueError))
def export_coco_command(
    output: Annotated[Path, typer.Argument(help="a run's output folder, e.g. out/sim-demo", show_default=False)],
    destination: Annotated[Path, typer.Argument(help="the COCO folder to write", show_default=False)],
    split: Annotated[str | None, typer.Option(help="only this split (train, val); default all")] = None,
) -> None:
    """Export a run's with-object images and object masks as a COCO dataset (images/, annotations.json),
    with the true empty scenes in empty/ (render-sim runs): the input of recipes/demo-build.yaml."""
    from spfactory.export import export_coco

    path = export_coco(output, destination, split=split)
    typer.echo(f"wrote {path}")


@command(app, also_user_errors=(FileNotFoundError,))
def audit(
    recipe: RecipeArg,
    set_: SetOption = None,
    report: Annotated[Path, typer.Option(help="folder for audit.md, audit.json and examples.png")] = Path("out/audit"),
    limit: Annotated[int | None, typer.Option(help="audit at most this many images")] = None,
    shortcut: Annotated[
        bool,
        typer.Option(
            help="also the shortcut gap: train a probe on the recipe's inpainting of the train recipe's sim run and "
            "one on its true empty views, evaluate both on both (about 15-25 minutes on 2 cores; the true-empty "
            "probe is trained once)"
        ),
    ] = False,
    train_recipe: Annotated[Path, typer.Option(help="the probe's train recipe")] = Path("recipes/train-shortcut.yaml"),
    eval_recipe: Annotated[Path, typer.Option(help="the probes' eval recipe")] = Path("recipes/eval-shortcut.yaml"),
) -> None:
    """Measure the real-image pipeline on sim renders whose empty scenes are known: detection
    precision/recall, mask IoU, inpainting PSNR/SSIM against the true empty render, verification;
    with --shortcut, whether a model trained on its inpainting learns where the fill is.

    The recipe's source must be `coco`, reading a folder written by `spfactory export-coco`."""
    from spfactory.audit import run_audit
    from spfactory.core.recipe import load_recipe

    probes = {"train_recipe": train_recipe, "eval_recipe": eval_recipe} if shortcut else None
    results = run_audit(load_recipe(recipe, set_ or []), report, limit=limit, shortcut=probes)
    typer.echo((report / "audit.md").read_text())
    typer.echo(f"report: {report / 'audit.md'} ({results['images']} images; examples: {report / 'examples.png'})")


@command(app, "train")
def train_command(recipe: RecipeArg, set_: SetOption = None, overwrite: OverwriteOption = False) -> None:
    """Train CLIP-UNet on shards with a train recipe (e.g. recipes/train-sim-demo.yaml).

    Re-running resumes from the latest checkpoint. Several GPUs:
    torchrun --nproc_per_node N -m spfactory train RECIPE"""
    from spfactory.train.recipe import load_train_recipe
    from spfactory.train.trainer import train

    resolved = load_train_recipe(recipe, set_ or [])
    summary = train(resolved, overwrite=overwrite)
    if summary["rank"] != 0:  # under torchrun, rank 0 reports
        return
    out = Path(resolved.output)
    if summary.get("already_trained"):
        typer.echo(f"{out} was already trained for {resolved.steps} steps")
    else:
        typer.echo(
            f"trained steps {summary['start_step']}-{summary['steps']} in {summary['seconds']} s: loss "
            f"{summary['first_loss']:.3f} -> {summary['last_loss']:.3f}; {summary['skipped']} samples skipped"
        )
    typer.echo(
        f"model: {out / 'model'}  (metrics: {out / 'metrics.jsonl'}, tensorboard --logdir {out / 'tensorboard'})"
    )


MethodOption = Annotated[
    list[str] | None,
    typer.Option(
        "--method",
        help="evaluate only these methods (clip_unet, prior_detector, vlm, empty, full, surfaces, centre); "
        "one the recipe lacks is added with its defaults",
    ),
]


@command(app, "eval")
def eval_command(recipe: RecipeArg, set_: SetOption = None, method: MethodOption = None) -> None:
    """Score SP methods (CLIP-UNet checkpoints, Prior+Detector, VLM boxes, trivial baselines) on shards
    with the paper's metrics (TrP, RSP, RSR, + IoU, Dice, precision, recall): report.md, report.json,
    examples.png in the recipe's output (e.g. recipes/eval-sim.yaml)."""
    from spfactory.eval import evaluate, load_eval_recipe

    resolved = load_eval_recipe(recipe, set_ or [], methods=method)
    evaluate(resolved)
    out = Path(resolved.output)
    typer.echo((out / "report.md").read_text())
    typer.echo(f"report: {out / 'report.md'} (JSON: {out / 'report.json'}; examples: {out / 'examples.png'})")


@command(app, "calibrate")
def calibrate_command(recipe: RecipeArg, set_: SetOption = None) -> None:
    """Choose a CLIP-UNet's threshold per category on calibration samples (other homes than the ones you
    report): thresholds.json, which an eval's `thresholds:` reads, and report.md in the recipe's output
    (e.g. recipes/calibrate-sim-ft-128.yaml)."""
    from spfactory.eval.calibrate import THRESHOLDS_FILE, calibrate, load_calibrate_recipe

    resolved = load_calibrate_recipe(recipe, set_ or [])
    calibrate(resolved)
    out = Path(resolved.output)
    typer.echo((out / "report.md").read_text())
    typer.echo(f"thresholds: {out / THRESHOLDS_FILE} (use it as `thresholds:` of this checkpoint in an eval recipe)")


@command(app, "eval-embodied")
def eval_embodied_command(recipe: RecipeArg, set_: SetOption = None) -> None:
    """Run a Stretch robot in SAPIEN through place episodes (explore, navigate to the SP map's largest
    region, place): success rate, failure breakdown and videos (MP4, GIF) in the recipe's output
    (e.g. recipes/embodied-demo.yaml)."""
    from spfactory.embodied.recipe import load_embodied_recipe
    from spfactory.embodied.run import evaluate_embodied

    resolved = load_embodied_recipe(recipe, set_ or [])
    evaluate_embodied(resolved)
    out = Path(resolved.output)
    typer.echo((out / "report.md").read_text())
    typer.echo(f"report: {out / 'report.md'} (JSON: {out / 'report.json'})")


@command(app)
def predict(
    checkpoint: Annotated[Path, typer.Argument(help="a model folder written by spfactory train", show_default=False)],
    images: Annotated[list[Path], typer.Argument(help="image files or folders of them", show_default=False)],
    category: Annotated[str, typer.Option(help="the object to place, e.g. vase", show_default=False)],
    out: Annotated[Path, typer.Option(help="where to write <name>.mask.png and <name>.overlay.png")] = Path(
        "out/predict"
    ),
    threshold: Annotated[float, typer.Option(min=0.0, max=1.0, help="sigmoid threshold of the mask")] = 0.5,
    device: Annotated[str, typer.Option(help="auto, cpu or cuda")] = "auto",
) -> None:
    """Predict where an object of CATEGORY could go in each image: a mask PNG and an overlay per image."""
    from spfactory.eval.predict import predict_images

    if device not in ("auto", "cpu", "cuda"):
        _fail(f"--device must be auto, cpu or cuda, got {device!r}")
    if not 0 < threshold < 1:
        _fail(f"--threshold must be between 0 and 1 (exclusive), got {threshold}")
    results = predict_images(checkpoint, images, category, out, threshold=threshold, device=device)
    failed = [r for r in results if r.error]
    for r in results:
        if r.error:
            typer.echo(f"{r.image}: skipped: {r.error}", err=True)
        else:
            typer.echo(f"{r.image}: {r.mask} ({100 * r.coverage:.1f}% of the image), {r.overlay}")
    if not results:
        _fail("no images: pass image files or folders holding .jpg/.png images")
    if failed:
        raise typer.Exit(1)


# --- human preference studies ------------------------------------------------------------------

study_app = typer.Typer(
    help="Human preference studies of SP predictions (the paper's HP): create one from eval outputs, serve "
    "the annotators' pages, report HP with confidence intervals.",
    no_args_is_help=True,
)
app.add_typer(study_app, name="study")
StudyArg = Annotated[Path, typer.Argument(help="a study folder made by `spfactory study create`", show_default=False)]


@command(study_app, "create")
def study_create(
    evals: Annotated[
        list[Path],
        typer.Argument(help="eval output folders, from eval recipes with save_predictions: true", show_default=False),
    ],
    out: Annotated[Path, typer.Option(help="the study folder to make")] = Path("out/study"),
    images: Annotated[int, typer.Option(help="how many images (a seeded random pick of the evaluated samples)")] = 400,
    per_annotator: Annotated[int, typer.Option(help="images per annotator (one assignment each)")] = 20,
    ratings: Annotated[int, typer.Option(help="annotators per image (at least; 2 or more for agreement)")] = 3,
    method: Annotated[
        list[str] | None, typer.Option("--method", help="rank only these methods (labels, as in report.json)")
    ] = None,
    seed: Annotated[int, typer.Option(help="which images, assignments and overlay orders")] = 0,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="delete an existing study folder, answers included")
    ] = False,
) -> None:
    """Make a study: images from the evals' saved predictions, each method's mask as an overlay, assignments
    of --per-annotator images (overlays in random order, methods unnamed), one secret link each."""
    from spfactory.study.create import create_study

    study = create_study(
        evals,
        out,
        images=images,
        per_annotator=per_annotator,
        ratings=ratings,
        methods=method,
        seed=seed,
        overwrite=overwrite,
    )
    typer.echo(
        f"{study.folder}: {len(study.items)} images, {len(study.methods)} methods ({', '.join(study.methods)}), "
        f"{len(study.assignments)} assignments of {per_annotator} images (every image in at least {ratings})\n"
        f"serve it with: spfactory study serve {study.folder}"
    )


@command(
    study_app,
    "serve",
    os_error="cannot listen on {host}:{port}: {strerror} (pass another --port, or stop what uses it)",
)
def study_serve(
    study: StudyArg,
    host: Annotated[str, typer.Option(help="address to listen on; 0.0.0.0 lets other machines reach it")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=0, max=65535, help="port (0: any free one)")] = 8000,
    base_url: Annotated[
        str | None, typer.Option(help="how annotators reach this server, for the links (default: http://HOST:PORT)")
    ] = None,
) -> None:
    """Serve the annotators' ranking pages and the admin page; every ranking is saved as it is submitted
    (SQLite), so stopping or killing the server loses nothing."""
    import signal

    from spfactory.study import load_study
    from spfactory.study.server import make_study_server, write_links
    from spfactory.study.store import Store

    loaded = load_study(study)
    server, url = make_study_server(study, host, port, base_url)
    links = write_links(loaded, url)
    if host not in ("127.0.0.1", "localhost", "::1"):
        typer.echo(f"note: listening on {host}: anyone who can reach it and has a link can answer; there is no TLS")
    typer.echo(f"serving {study} at {url} (Ctrl-C stops it; answers are saved as they arrive)")
    typer.echo(f"admin page: {url}/admin/{Store(loaded.answers_path).admin_token()}")
    typer.echo(f"{len(loaded.assignments)} annotator links, one per person: {links}")
    signal.signal(signal.SIGTERM, _interrupt)  # `kill` stops it like Ctrl-C does
    server.serve_forever()  # returns on Ctrl-C: werkzeug's server catches the KeyboardInterrupt
    typer.echo(f"stopped; the answers are in {loaded.answers_path}")


def _interrupt(*_) -> None:
    raise KeyboardInterrupt


@command(study_app, "export", os_error="cannot write: {strerror}: {filename}")
def study_export(
    study: StudyArg,
    out: Annotated[Path | None, typer.Option(help="file to write (default: print)")] = None,
    format_: Annotated[str, typer.Option("--format", help="json or csv")] = "json",
) -> None:
    """Every saved ranking: assignment, image key and category, ranking (method labels, best first), the
    order the overlays were shown in, seconds taken, time."""
    from spfactory.study import load_study
    from spfactory.study.export import to_csv, to_json

    if format_ not in ("json", "csv"):
        _fail(f"--format must be json or csv, got {format_!r}")
    text = (to_json if format_ == "json" else to_csv)(load_study(study))
    if out is not None:
        out.write_text(text)
    typer.echo(text if out is None else f"wrote {out}", nl=out is not None)


@command(study_app, "report")
def study_report(
    study: StudyArg,
    out: Annotated[Path | None, typer.Option(help="report folder (default: STUDY/report)")] = None,
    bootstrap: Annotated[int, typer.Option(help="bootstrap resamples of the annotators")] = 10000,
    seed: Annotated[int, typer.Option(help="seed of the bootstrap")] = 0,
) -> None:
    """HP per method (% ranked best) with bootstrap confidence intervals over annotators, mean rank,
    Kendall's W agreement: report.md, report.json, hp.png."""
    from spfactory.study.report import write_report

    write_report(study, out, bootstrap=bootstrap, seed=seed)
    folder = out or study / "report"
    typer.echo((folder / "report.md").read_text())
    typer.echo(f"report: {folder / 'report.md'} (JSON: {folder / 'report.json'}; plot: {folder / 'hp.png'})")
