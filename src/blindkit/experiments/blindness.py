"""``blindkit experiment blindness``: the ablation harness of the Siamese objective.

For each dataset it trains the non-blind baseline (:class:`~blindkit.tasks.VQVAETask`) and
each named blind variant (:class:`~blindkit.tasks.BlindTask` with other arguments) at an equal
budget — the same network, steps, batches and seed, through :func:`blindkit.engine.fit` and
the shipped recipes — and scores every one on held-out data with :func:`blindkit.evaluation.evaluate`:

* ``carpark``: the car-park simulator's Siamese pairs (the same view rendered without and
  with cars; ``recipes/quickstart.yaml``), scored on held-out *rendered* pairs (another seed:
  other cars, light and lamps) and on a fixed *pasted* overlay set made from them;
* ``coco_person`` / ``coco_car``: COCO128 (``--coco-root``) with the recipes
  ``coco_person_blind`` / ``coco_car_blind`` (training split only), scored on a fixed pasted
  overlay set made from the held-out images only.

``OUT/results.json`` and ``OUT/results.md`` hold one row per dataset, evaluation set and
variant (means ± standard deviations over ``--seeds``), ``OUT/<dataset>.png`` a picture.
Everything a stage writes stays in ``OUT/<dataset>/``; a checkpoint already there for the
same recipe, preset and seed is reused (``--force`` trains again).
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

from blindkit.errors import BlindkitError
from blindkit.experiments.blindness_config import DATASETS, PRESETS, VARIANTS, BlindnessPreset

__all__ = [
    "DATASETS",
    "PRESETS",
    "VARIANTS",
    "BlindnessError",
    "BlindnessPreset",
    "removal_share",
    "run_blindness",
]


class BlindnessError(BlindkitError, RuntimeError):
    """A stage of the harness failed; the message names the stage and where to look."""


class _Log:
    def __init__(self) -> None:
        self.t0 = time.perf_counter()

    def __call__(self, msg: str) -> None:
        print(f"[blindness {time.perf_counter() - self.t0:7.1f}s] {msg}", flush=True)


def _preset_fragment(p: BlindnessPreset, dataset: str) -> dict[str, Any]:
    """Steps, sizes and quiet trainer settings shared by every training of the preset."""
    frag: dict[str, Any] = {
        "trainer": {
            "max_steps": p.steps,
            "enable_progress_bar": False,
            "enable_model_summary": False,
            "check_val_every_n_epoch": 1_000_000,  # the harness evaluates; no validation
            "num_sanity_val_steps": 0,
            "callbacks": [
                {
                    "class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                    "init_args": {"save_on_train_epoch_end": True, "save_last": True},
                }
            ],
        },
        "data": {"init_args": {"image_size": p.image_size, "batch_size": p.batch_size}},
    }
    if dataset == "carpark":
        frag["data"]["init_args"]["cutout_size"] = p.image_size
    else:  # the recipes' single persistent worker costs start-up time for short runs
        frag["data"]["init_args"].update(num_workers=0, persistent_workers=False)
    if p.net:
        frag["model"] = {"init_args": {"net": {"class_path": "vqvae2", "init_args": p.net}}}
    return frag


def _coco_fragment(root: Path) -> dict[str, Any]:
    from blindkit.recipe import load_recipe

    src = load_recipe("data/coco_person")["data"]["init_args"]["sources"][0]
    init = dict(src["init_args"])
    init["annotation_file"] = str(root / "annotations" / "instances_train2017.json")
    init["image_dir"] = str(root / "train2017")
    return {"data": {"init_args": {"sources": [{**src, "init_args": init}]}}}


@dataclass
class _Dataset:
    """What one dataset needs: its training recipes and its held-out evaluation sets.

    Attributes:
        name: the dataset.
        base: its shipped recipe.
        fragments: recipe fragments merged after ``base`` (preset sizes, data paths).
        eval_sets: evaluation set name -> folder.
    """

    name: str
    base: str
    fragments: list[dict[str, Any]]
    eval_sets: dict[str, Path]


def _prepare(
    name: str, out: Path, p: BlindnessPreset, coco_root: Path, seed: int, log: _Log
) -> _Dataset:
    from blindkit.data.datamodule import BlindDataModule
    from blindkit.data.overlay_set_make import make_overlay_set
    from blindkit.engine import build_datamodule
    from blindkit.experiments import quickstart as qs

    base, sets = DATASETS[name]
    root = out / name
    fragments = [_preset_fragment(p, name)]
    qs.write_record(root / "recipe_preset.yaml", fragments[0], p.name)
    held_frag: dict[str, Any]
    eval_sets: dict[str, Path] = {}
    if name == "carpark":
        qp = qs.Preset(
            name=p.name,
            size=p.image_size,
            floors=p.carpark_floors,
            pretrain_pairs=p.carpark_pairs,
            pretrain_days=4 if p.carpark_pairs >= 100 else 2,
            eval_pairs=p.carpark_eval_pairs,
            overlay_set_n=p.overlay_set_n,
        )
        splits, _ = qs.make_data(root, qp, seed, False, qs._Log())
        min_area = qs._recipe_min_area() * (p.image_size / 64) ** 2
        fragments.append(qs.data_fragment(splits["train"], min_area))
        held_frag = qs.data_fragment(splits["heldout"], min_area, held_out_fraction=1.0)
        eval_sets["rendered"] = splits["heldout"]
    else:
        if not (coco_root / "annotations" / "instances_train2017.json").is_file():
            raise BlindnessError(
                f"{coco_root}: no annotations/instances_train2017.json (COCO128 for {name}); "
                "pass --coco-root or leave the dataset out with --datasets"
            )
        fragments.append(_coco_fragment(coco_root))
        held_frag = json.loads(json.dumps(fragments[-1]))
    held_frag["data"].setdefault("init_args", {}).update(
        image_size=p.image_size, num_workers=0, persistent_workers=False
    )
    qs.write_record(root / "recipe_data.yaml", fragments[-1], "the training data")
    qs.write_record(root / "recipe_heldout.yaml", held_frag, "the held-out images")
    set_dir = root / "overlay_set"
    if not (set_dir / "manifest.json").is_file():
        dm = build_datamodule([base, held_frag])
        if not isinstance(dm, BlindDataModule):
            raise BlindnessError(f"{base}: the data is {type(dm).__name__}, not blind pairs")
        log(f"{name}: writing a fixed overlay set of {p.overlay_set_n} held-out samples")
        make_overlay_set(dm, set_dir, p.overlay_set_n, seed, overwrite=True)
    if "pasted" in sets:
        eval_sets["pasted"] = set_dir
    return _Dataset(name, base, fragments, eval_sets)


def _fit(
    ds: _Dataset,
    label: str,
    overrides: dict[str, Any],
    variant: dict[str, Any],
    root: Path,
    seed: int,
    force: bool,
    log: _Log,
    train: bool = True,
) -> tuple[Path, float] | None:
    """Train once (or reuse ``root``'s finished run); returns the checkpoint and wall seconds.

    Trains through :func:`blindkit.engine.fit` with the dataset's recipes, the ``variant``
    fragment and ``overrides``. With ``train=False`` a run that is not already finished is
    skipped (``None``).
    """
    from blindkit import engine

    done = root / "done.json"
    recipes: list[str | dict[str, Any]] = [ds.base, *ds.fragments, *([variant] if variant else [])]
    overrides = {**overrides, "seed_everything": seed, "trainer.default_root_dir": str(root)}
    what = json.loads(json.dumps({"recipes": recipes, "overrides": overrides}))
    if done.is_file() and not force:
        info = json.loads(done.read_text())
        if info.get("run") == what and Path(info["ckpt"]).is_file():
            log(f"{ds.name}: reusing {label} (seed {seed}) from {root}")
            return Path(info["ckpt"]), float(info["wall_s"])
    if not train:
        log(f"{ds.name}: no finished run of {label} (seed {seed}) in {root}: skipped (--no-train)")
        return None
    if root.exists():
        shutil.rmtree(root)
    log(f"{ds.name}: training {label} (seed {seed}): {ds.base} + fragments, {overrides}")
    t0 = time.perf_counter()
    try:
        ckpt = engine.fit(recipes, overrides)
    except BlindkitError as exc:
        raise BlindnessError(f"{ds.name}: training {label} failed: {exc}") from exc
    wall = time.perf_counter() - t0
    root.mkdir(parents=True, exist_ok=True)
    done.write_text(json.dumps({"run": what, "ckpt": str(ckpt), "wall_s": wall}))
    log(f"{ds.name}: {label} (seed {seed}) trained in {wall:.0f} s: {ckpt}")
    return ckpt, wall


def removal_share(
    blind: float | None, nonblind: float | None, reference: float | None
) -> float | None:
    """How much of the reference's gain inside M the blind model makes: 0 none, 1 all.

    ``(blind − non-blind) / (reference − non-blind)`` of the PSNRs inside M, where the
    reference is the non-blind model fed Telea's mask-given inpainting. ``None`` when a figure
    is missing or the reference gains nothing over the non-blind model.
    """
    if blind is None or nonblind is None or reference is None or reference <= nonblind:
        return None
    return (blind - nonblind) / (reference - nonblind)


def _spatial(leak: dict[str, Any]) -> dict[str, Any]:
    """A network's spatial probe entry (``None`` figures where metrics have none)."""
    empty = {"accuracy": None, "ci_low": None, "ci_high": None, "n_test": 0}
    return leak.get("spatial_probe") or empty


def _row(metrics: dict[str, Any], ckpt: Path, wall: float) -> dict[str, Any]:
    """The figures of one (variant, evaluation set) from ``evaluate``'s metrics."""
    from blindkit.checkpoint import load_checkpoint

    (cls,) = list(metrics["classes"])[:1]
    c = metrics["classes"][cls]
    img = c["images"]

    def psnr(key: str, region: str) -> float | None:
        v = img.get(key, {}).get(region, {}).get("psnr")
        return None if v is None else float(v)

    leak = c["leakage"]["model"]
    probe = leak["probe"]
    spatial = _spatial(leak)
    book = metrics["codebook"]["model"]
    row: dict[str, Any] = {
        "psnr_inside": psnr("model", "inside"),
        "psnr_outside": psnr("model", "outside"),
        "psnr_whole": psnr("model", "whole"),
        "telea_inside": psnr("telea", "inside"),
        "navier_stokes_inside": psnr("navier_stokes", "inside"),
        "identity_inside": psnr("identity", "inside"),
        "nonblind_inside": psnr("vqvae_baseline", "inside"),
        "nonblind_outside": psnr("vqvae_baseline", "outside"),
        "perplexity_top": book["top"]["perplexity"],
        "perplexity_bottom": book["bottom"]["perplexity"],
        "usage_top": book["top"]["usage"],
        "usage_bottom": book["bottom"]["usage"],
        "shift_ratio": leak.get("latent_shift_ratio"),
        "probe": probe["accuracy"],
        "probe_ci": [probe["ci_low"], probe["ci_high"]],
        "probe_n_test": probe["n_test"],
        "spatial_probe": spatial["accuracy"],
        "spatial_probe_ci": [spatial["ci_low"], spatial["ci_high"]],
        "spatial_probe_n_test": spatial["n_test"],
        "n_images": c["n_images"],
        "wall_s": round(wall, 1),
    }
    if "vqvae_baseline" in c["leakage"]:
        bl = c["leakage"]["vqvae_baseline"]
        row["nonblind_shift_ratio"] = bl.get("latent_shift_ratio")
        row["nonblind_probe"] = bl["probe"]["accuracy"]
        row["nonblind_spatial_probe"] = _spatial(bl)["accuracy"]
    if "telea_vqvae" in c["leakage"]:  # the non-blind model fed Telea's mask-given inpainting
        row["reference_inside"] = psnr("telea_vqvae", "inside")
        row["reference_outside"] = psnr("telea_vqvae", "outside")
        row["reference_shift_ratio"] = c["leakage"]["telea_vqvae"].get("latent_shift_ratio")
        row["reference_probe"] = c["leakage"]["telea_vqvae"]["probe"]["accuracy"]
        row["reference_spatial_probe"] = _spatial(c["leakage"]["telea_vqvae"])["accuracy"]
        row["removal_share"] = removal_share(
            row["psnr_inside"], row.get("nonblind_inside"), row["reference_inside"]
        )
        bb = metrics["codebook"]["vqvae_baseline"]
        for lv in ("top", "bottom"):
            row[f"nonblind_perplexity_{lv}"] = bb[lv]["perplexity"]
            row[f"nonblind_usage_{lv}"] = bb[lv]["usage"]
    state = load_checkpoint(ckpt).get("blindkit_collapse_monitor") or {}
    row["loss_l_end_over_min"] = state.get("loss_l_end_over_min")
    row["collapse_warning_step"] = state.get("warned_at")
    return row


def run_blindness(
    out: Path,
    p: BlindnessPreset,
    variants: Sequence[str],
    datasets: Sequence[str],
    seeds: int = 1,
    coco_root: Path = Path("../shared/data/coco128"),
    force: bool = False,
    threads: int | None = 1,
    train: bool = True,
) -> dict[str, Any]:
    """Train and score the baseline and every variant on every dataset; write the results.

    Args:
        out: output folder (results, recipes, checkpoints, overlay sets).
        p: the sizes (:data:`PRESETS`).
        variants: names from :data:`VARIANTS`.
        datasets: names from :data:`DATASETS`.
        seeds: trainings per variant (seeds ``0 .. seeds-1``); data and sets use seed 0.
        coco_root: the COCO128 folder (``annotations/``, ``train2017/``).
        force: train again even where a finished run is in ``out``.
        threads: torch CPU threads (``None`` keeps torch's default).
        train: train what is missing; ``False`` scores only the runs already finished in
            ``out`` (the others are skipped and logged).

    Returns:
        The content of ``results.json``.

    Raises:
        BlindnessError: an unknown name, missing data or a failed training.
    """
    from blindkit.evaluation import evaluate
    from blindkit.experiments import quickstart as qs
    from blindkit.experiments.blindness_report import save_picture, write_results

    for v in variants:
        if v not in VARIANTS:
            raise BlindnessError(f"unknown variant {v!r}; known: {', '.join(VARIANTS)}")
    for d in datasets:
        if d not in DATASETS:
            raise BlindnessError(f"unknown dataset {d!r}; known: {', '.join(DATASETS)}")
    if seeds < 1:
        raise BlindnessError(f"--seeds must be >= 1, got {seeds}")
    before = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    log = _Log()
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {
        "preset": asdict(p),
        "variants": {v: VARIANTS[v][0] for v in variants},
        "seeds": seeds,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "rows": [],
    }
    try:
        for name in datasets:
            ds = _prepare(name, out, p, coco_root, 0, log)
            runs: dict[str, list[tuple[Path, float] | None]] = {"nonblind": []}
            for seed in range(seeds):
                runs["nonblind"].append(
                    _fit(
                        ds,
                        "nonblind",
                        {"model": "vqvae"},
                        {},
                        out / name / "train" / f"nonblind_s{seed}",
                        seed,
                        force,
                        log,
                        train,
                    )
                )
            for v in variants:
                frag = {"model": {"init_args": VARIANTS[v][1]}} if VARIANTS[v][1] else {}
                qs.write_record(
                    out / name / f"variant_{v}.yaml", frag, f"variant {v}: {VARIANTS[v][0]}"
                )
                runs[v] = [
                    _fit(ds, v, {}, frag, out / name / "train" / f"{v}_s{s}", s, force, log, train)
                    for s in range(seeds)
                ]
            for set_name, set_dir in ds.eval_sets.items():
                for v in variants:
                    for seed, run in enumerate(runs[v]):
                        base = runs["nonblind"][seed]
                        if run is None or base is None:
                            continue
                        (ckpt, wall), base_ckpt = run, base[0]
                        where = out / name / "eval" / set_name / f"{v}_s{seed}"
                        m = evaluate(
                            ckpt,
                            set_dir,
                            baseline_ckpt=base_ckpt,
                            out_dir=where,
                            batch_size=p.eval_batch,
                            progress=False,
                        )
                        row = _row(m, ckpt, wall)
                        row.update(dataset=name, eval_set=set_name, variant=v, seed=seed)
                        row["nonblind_wall_s"] = round(base[1], 1)
                        results["rows"].append(row)
                        log(
                            f"{name}/{set_name} {v} s{seed}: PSNR in {row['psnr_inside']:.2f} "
                            f"(Telea {row['telea_inside']:.2f}, non-blind "
                            f"{row['nonblind_inside']:.2f}), out {row['psnr_outside']:.2f} "
                            f"(non-blind {row['nonblind_outside']:.2f}), shift "
                            f"{_f(row['shift_ratio'])}, probe {_f(row['probe'])}"
                        )
                firsts = {v: r[0] for v in variants if (r := runs[v][0]) is not None}
                base0 = runs["nonblind"][0]
                if firsts and base0 is not None:
                    save_picture(set_dir, firsts, base0[0], out / f"{name}_{set_name}.png")
            write_results(out, results)
    finally:
        torch.set_num_threads(before)
    write_results(out, results)
    return results


def _f(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3f}"
