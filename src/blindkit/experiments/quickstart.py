"""``blindkit experiment quickstart``: the main job, from nothing to a blindness report.

The chain (each stage reuses what a previous run left in ``--out`` when it still fits):

1. *Data* (:mod:`blindkit.sim.carpark`): a pretraining split of Siamese car-park views (the
   same view rendered without and with parked cars) written as PNGs plus COCO instances of
   the cars, and a held-out split rendered from another seed (other cars, light and lamps).
2. *Training* through :func:`blindkit.engine.fit` (the same LightningCLI as ``blindkit fit``)
   with the preset's recipe (``recipes/quickstart.yaml``, or one composing it): the pretraining
   split is read back by :class:`~blindkit.data.CocoInstances` exactly as real data (cars cut
   out of the frames with cars, pasted onto the car-free frames); a car-blind
   :class:`~blindkit.tasks.BlindTask`, then the non-blind :class:`~blindkit.tasks.VQVAETask`
   trained identically (the override ``model: vqvae``: network, steps, batches, seed kept).
3. *Overlay set* (:func:`blindkit.data.overlay_set_make.make_overlay_set`): fixed samples made
   only from the held-out split, one pasted car each.
4. *Evaluation* (:func:`blindkit.evaluation.evaluate`) against identity, Telea and
   Navier-Stokes inpainting given the mask and the non-blind VQ-VAE, on the overlay set and on
   the held-out rendered pairs; ``report.md``, ``metrics.json`` and grids in ``--out``.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
import yaml

from blindkit.errors import BlindkitError
from blindkit.experiments.presets import load_presets
from blindkit.experiments.quickstart_report import headline, write_quickstart_report

__all__ = ["PRESETS", "Preset", "QuickstartError", "run_quickstart"]

RECIPE = "quickstart"


class QuickstartError(BlindkitError, RuntimeError):
    """A stage of the quickstart failed; the message names the stage and where to look."""


@dataclass(frozen=True)
class Preset:
    """Sizes of one quickstart run.

    Args:
        name: the preset's name.
        size: side of the rendered frames in pixels (the recipe's ``image_size`` must match).
        floors: storeys of the car park.
        pretrain_pairs: Siamese views of the pretraining split.
        pretrain_days: days (car layouts and light) of the pretraining split.
        eval_pairs: rendered views of the held-out split.
        overlay_set_n: samples of the fixed overlay set.
        eval_batch: images per forward pass in evaluation.
        recipe: the recipe both trainings run (a shipped name or a file); it is
            ``recipes/quickstart.yaml`` or composes it, and the run adds the split's paths.
    """

    name: str
    size: int
    floors: int
    pretrain_pairs: int
    pretrain_days: int
    eval_pairs: int
    overlay_set_n: int
    eval_batch: int = 32
    recipe: str = RECIPE


#: ``default`` (about ten minutes on a 2-core CPU) and ``tiny`` (seconds, for the tests), read
#: from ``blindkit/experiments/presets/quickstart.yaml``.
PRESETS: dict[str, Preset] = load_presets(Preset, "quickstart.yaml")


class _Log:
    """``[quickstart  12.3s] message`` lines on stdout."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()

    def __call__(self, msg: str) -> None:
        print(f"[quickstart {time.perf_counter() - self.t0:6.1f}s] {msg}", flush=True)


# --------------------------------------------------------------------------- data
def _split_ok(root: Path, data: Any, pairs: int) -> bool:
    """Whether ``root`` holds a rendered pair split of exactly these options."""
    doc_path = root / "carpark.json"
    split = root / "pretrain"
    if not (doc_path.is_file() and (split / "manifest.json").is_file()):
        return False
    if not (split / "instances.json").is_file():
        return False
    try:
        doc = json.loads(doc_path.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return bool(doc.get("data") == asdict(data) and doc.get("pretrain", {}).get("pairs") == pairs)


def make_data(
    out: Path, p: Preset, seed: int, force: bool, log: _Log
) -> tuple[dict[str, Path], set[str]]:
    """Render (or reuse) the pretraining and held-out splits.

    Returns:
        The split folders (``train``, ``heldout``) and the keys of those rendered anew.
    """
    from blindkit.sim.carpark.writer import CarparkData, write_pretrain

    roots = {"train": out / "data" / "train", "heldout": out / "data" / "heldout"}
    plan = [
        ("train", CarparkData(size=p.size, floors=p.floors, seed=seed), p.pretrain_pairs),
        ("heldout", CarparkData(size=p.size, floors=p.floors, seed=seed + 1000), p.eval_pairs),
    ]
    rendered: set[str] = set()
    for key, data, n in plan:
        root = roots[key]
        if not force and _split_ok(root, data, n):
            log(f"reusing the {key} split already rendered in {root} ({n} views)")
            continue
        log(f"rendering the {key} split: {n} car-park views at {p.size} px (seed {data.seed})")
        if (root / "pretrain").exists():
            shutil.rmtree(root / "pretrain")
        write_pretrain(root, data, n, p.pretrain_days if key == "train" else 2, progress=True)
        rendered.add(key)
    return {k: v / "pretrain" for k, v in roots.items()}, rendered


def data_fragment(
    split: Path, min_area: float, held_out_fraction: float | None = None
) -> dict[str, Any]:
    """The recipe fragment whose ``data.sources`` read one rendered split as real data.

    The split's ``instances.json`` lists the frames with cars (their car instances give the
    cut-outs and the natural images) and, without annotations, their car-free twins in
    ``clean/`` (the backgrounds): one ``coco`` source, as for a real COCO folder.

    Args:
        split: the rendered split's folder.
        min_area: the smallest car cut out, in pixels.
        held_out_fraction: when given, the fraction of images held out (``1.0``: every image,
            for an overlay set made from a held-out rendering).
    """
    init: dict[str, Any] = {
        "sources": [
            {
                "class_path": "coco",
                "init_args": {
                    "annotation_file": str(split / "instances.json"),
                    "image_dir": str(split),
                    "min_area": min_area,
                    "min_visibility": 0.5,
                    "name": "carpark",
                },
            }
        ]
    }
    if held_out_fraction is not None:
        init["held_out"] = {
            "class_path": "blindkit.data.source.HeldOutSplit",
            "init_args": {"fraction": held_out_fraction},
        }
    return {"data": {"class_path": "blind-pairs", "init_args": init}}


def write_record(path: Path, doc: dict[str, Any], comment: str) -> Path:
    """Write a recipe fragment the run used, for the record (``blindkit fit --config`` takes it).

    The run hands ``doc`` itself to :mod:`blindkit.engine`; nothing reads the file back.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump({"blindkit_recipe": 1, **doc}, sort_keys=False)
    path.write_text(f"# {comment}\n{text}")
    return path


# --------------------------------------------------------------------------- training
def fit(
    name: str,
    recipes: Sequence[str | dict[str, Any]],
    overrides: dict[str, Any],
    root: Path,
    log: _Log,
) -> tuple[Path, int]:
    """Train through :func:`blindkit.engine.fit`; returns the checkpoint and its step.

    ``root`` (the run's ``default_root_dir``) is emptied first, so the checkpoint is this run's.

    Raises:
        QuickstartError: the recipes do not build or the training failed (names why).
    """
    from blindkit import engine
    from blindkit.checkpoint import load_checkpoint

    if root.exists():
        shutil.rmtree(root)
    overrides = {**overrides, "trainer.default_root_dir": str(root)}
    shown = [r if isinstance(r, str) else "(split paths)" for r in recipes]
    log(f"training the {name} encoder: {' + '.join(shown)}, {overrides}")
    try:
        ckpt = engine.fit(recipes, overrides)
    except BlindkitError as exc:
        raise QuickstartError(f"training the {name} encoder failed: {exc}") from exc
    return ckpt, int(load_checkpoint(ckpt).get("global_step", -1))


def recipe_max_steps(recipes: Sequence[str | dict[str, Any]]) -> int | None:
    """``trainer.max_steps`` of the recipes merged."""
    from blindkit.engine import load

    steps = (load(recipes).merged.get("trainer") or {}).get("max_steps")
    return None if steps is None or int(steps) < 0 else int(steps)


def _recipe_min_area(recipe: str = RECIPE) -> float:
    """``min_area`` of the recipe's first source (the smallest car cut out, at 64 px)."""
    from blindkit.recipe import load_recipe

    try:
        return float(
            load_recipe(recipe)["data"]["init_args"]["sources"][0]["init_args"]["min_area"]
        )
    except (KeyError, IndexError, TypeError) as exc:
        raise QuickstartError(
            f"{recipe}: data.init_args.sources[0].init_args.min_area is missing"
        ) from exc


# --------------------------------------------------------------------------- the chain
def run_quickstart(
    out: Path, p: Preset, seed: int = 0, force_data: bool = False, threads: int | None = 1
) -> dict[str, Any]:
    """Run every stage and write ``report.md``; returns the summary of ``quickstart.json``.

    Args:
        out: the output folder (created; data and overlay set in it are reused when they fit).
        p: the sizes (:data:`PRESETS`).
        seed: seed of the data and of both trainings (the held-out split uses ``seed + 1000``).
        force_data: render the splits again even when they fit.
        threads: torch CPU threads during the run (restored afterwards); ``None`` keeps them.

    Raises:
        QuickstartError: a training failed or stopped before its last step.
        ValueError: bad data, recipe or evaluation input (the message names the file).
    """
    before = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        return _run(out, p, seed, force_data)
    finally:
        torch.set_num_threads(before)


def _run(out: Path, p: Preset, seed: int, force_data: bool) -> dict[str, Any]:
    from blindkit.data.datamodule import BlindDataModule
    from blindkit.data.overlay_set import OverlaySet
    from blindkit.data.overlay_set_make import make_overlay_set
    from blindkit.engine import build_datamodule
    from blindkit.evaluation import evaluate

    log, cpu0 = _Log(), time.process_time()
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}

    def stage(key: str, start: float) -> None:
        timings[key] = round(time.perf_counter() - start, 1)

    s = time.perf_counter()
    splits, rendered_now = make_data(out, p, seed, force_data, log)
    stage("data", s)
    min_area = _recipe_min_area(p.recipe) * (p.size / 64) ** 2  # the recipe's is for 64 px
    train_data = data_fragment(splits["train"], min_area)
    train_cfg = write_record(
        out / "recipe_train.yaml",
        train_data,
        "the pretraining split, written by blindkit experiment quickstart",
    )
    recipes: list[str | dict[str, Any]] = [p.recipe, train_data]
    ckpts: dict[str, Path] = {}
    steps: dict[str, int] = {}
    want = recipe_max_steps(recipes)
    for name, model in (("blind", {}), ("nonblind", {"model": "vqvae"})):
        s = time.perf_counter()
        overrides = {**model, "seed_everything": seed}
        ckpts[name], steps[name] = fit(name, recipes, overrides, out / "train" / name, log)
        stage(f"train_{name}", s)
        log(
            f"{name} checkpoint: {ckpts[name]}, step {steps[name]} ({timings[f'train_{name}']:.0f} s)"
        )
        if want is not None and steps[name] != want:
            raise QuickstartError(
                f"the {name} training stopped at step {steps[name]} of {want} ({ckpts[name]}); "
                "was it interrupted (Lightning stops gracefully on SIGTERM)? Run again"
            )

    s = time.perf_counter()
    set_dir = out / "overlay_set"
    held_data = data_fragment(splits["heldout"], min_area, held_out_fraction=1.0)
    write_record(
        out / "recipe_heldout.yaml",
        held_data,
        "the held-out split (every image held out), written by blindkit experiment quickstart",
    )
    dm = build_datamodule([p.recipe, held_data])
    if not isinstance(dm, BlindDataModule):
        raise QuickstartError(f"the recipe's data is {type(dm).__name__}, not a BlindDataModule")
    if "heldout" not in rendered_now and _set_ok(set_dir, p.overlay_set_n, seed, dm.size):
        log(f"reusing the overlay set in {set_dir}")
    else:
        log(f"writing a fixed overlay set of {p.overlay_set_n} held-out samples to {set_dir}")
        make_overlay_set(dm, set_dir, p.overlay_set_n, seed, overwrite=True, progress=True)
    stage("overlay_set", s)

    def score(images: Path, where: Path) -> dict[str, Any]:
        return evaluate(
            ckpts["blind"],
            images,
            baseline_ckpt=ckpts["nonblind"],
            out_dir=where,
            batch_size=p.eval_batch,
            progress=True,
        )

    s = time.perf_counter()
    log("evaluating on the overlay set (pasted cars) against the baselines")
    metrics = score(set_dir, out)
    log("evaluating on the held-out rendered pairs (cars rendered in the scene)")
    rendered = score(splits["heldout"], out / "rendered")
    stage("evaluate", s)
    timings["total"] = round(time.perf_counter() - log.t0, 1)
    timings["cpu"] = round(time.process_time() - cpu0, 1)  # what one free core would take
    summary = {
        "preset": asdict(p),
        "seed": seed,
        "threads": torch.get_num_threads(),
        "timings_s": timings,
        "checkpoints": {k: str(v) for k, v in ckpts.items()},
        "steps": steps,
        "configs": [p.recipe, str(train_cfg)],
        "overlay_set": str(set_dir),
        "overlay_set_images": len(OverlaySet(set_dir)),
        "headline": headline(metrics),
        "rendered_headline": headline(rendered),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }
    (out / "quickstart.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_quickstart_report(out, summary)
    return summary


def _set_ok(root: Path, n: int, seed: int, size: tuple[int, int]) -> bool:
    """Whether ``root`` holds an overlay set of ``n`` samples, this seed and image size."""
    try:
        manifest = json.loads((root / "manifest.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return bool(
        manifest.get("seed") == seed
        and len(manifest.get("samples", [])) == n
        and manifest.get("size") == list(size)
    )
