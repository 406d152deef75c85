"""``blindkit experiment carpark``: the paper's car-park localisation (§IV-A, Tables I-III).

The whole chain, from nothing:

1. *Data* (``blindkit.sim.carpark``): four runs D1T1, D1T2, D1T3, D2T1 and a pretraining
   split of its own days. D1T3 is D1T1's views with every parked car redrawn (day 1's light
   and structure), so D1T1 against D1T3 isolates the cars and D2T1 changes cars and light. Cross-floor data (Table I) has structurally identical floors (no floor
   cues) and the centre camera; cross-run data (Tables II, III) has all floors and the
   three cameras, with colour-coded floors (otherwise the six identical storeys could not
   be told apart from the structure, and 6-DoF z would be a guess).
2. *Encoders*: a car-blind VQ-VAE-2 (:class:`~blindkit.tasks.BlindTask`) and a non-blind
   one (:class:`~blindkit.tasks.VQVAETask`), trained identically (same network, steps,
   batches and seed) on the pretraining split. Pairs come from the simulator: the same view
   rendered without and with cars, so x_c and x_c' differ only by the class and M is exact.
   The same split is also written as COCO instances for :class:`~blindkit.data.CocoInstances`.
3. *Pose models*: :class:`~blindkit.downstream.PoseNetTask` (from scratch), and
   :class:`~blindkit.downstream.PoseRegressionTask` heads on each frozen encoder, loaded
   from its checkpoint.
4. *Tables*: Table I (train floor 2 of D1T1, 2-D median error on floor 1 of each run and on
   the training sequence); Tables II/III (train all floors of D1T2 per camera, 6-DoF median
   error on D1T1, D1T3 and D2T1); the car sensitivity (median change of the predicted pose
   between D1T1 and D1T3). ``results.md``, ``results.json`` and per-floor trajectory plots.

With ``Preset.seeds`` (``--seeds N``) the encoders and pose models are trained with N seeds on
the same data and every cell is a mean +- standard deviation.

Every table also has the *reference* row (``Preset.reference``): the non-blind encoder + head
trained and tested on frames with every car inpainted from its true mask
(:mod:`blindkit.experiments.carpark_reference`), and states the measured car-pixel and
changed-pixel fractions of its data (:mod:`blindkit.experiments.carpark_fractions`). A preset
can keep only some cameras (``Preset.cameras``) and drop Table I (``Preset.crossfloor``): the
``fast`` preset of the distraction sweep (:mod:`blindkit.experiments.carpark_sweep`).
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import Dataset

from blindkit.downstream import (
    LatentFrames,
    PoseFrames,
    PoseHead,
    PoseRegressionTask,
    pose_errors,
)
from blindkit.downstream.data import encode_dataset
from blindkit.experiments.carpark_fractions import frame_fractions
from blindkit.experiments.carpark_presets import PRESETS, Preset
from blindkit.experiments.carpark_reference import telea_frames
from blindkit.experiments.carpark_report import write_report
from blindkit.experiments.carpark_stages import (
    RUNS,
    DataChange,
    InMemoryPairs,
    fit_head,
    fit_posenet,
    log_stage,
    make_data,
    pose_change,
    predict,
    train_encoder,
)
from blindkit.experiments.carpark_stats import aggregate
from blindkit.sim.carpark.layout import CarparkLayout

__all__ = ["PRESETS", "Preset", "run_experiment"]

MODELS = ("posenet", "nonblind", "blind")
#: The reference row's model: the non-blind encoder's head on car-inpainted frames.
REFERENCE = "reference"
#: Tables II/III and the distractor run: the test run of each cross-run table.
CROSSRUN = (("table2", "D1T1"), ("table_d1t3", "D1T3"), ("table3", "D2T1"))

Key = tuple[str, str, str]


# --------------------------------------------------------------------------- the chain
def run_experiment(
    out: Path,
    p: Preset,
    seed: int = 0,
    reuse: bool = False,
    distraction: DataChange | None = None,
) -> dict[str, Any]:
    """Run every stage of the experiment and write the report; returns ``results.json``.

    The data is rendered once (from ``seed``); the encoders and pose models are trained
    ``p.seeds`` times, with the seeds ``seed, seed + 1, ...``, and every cell is reported as
    the mean and standard deviation over them (:mod:`blindkit.experiments.carpark_stats`).

    Args:
        out: output folder.
        p: the preset (``p.seeds``: how many training seeds).
        seed: seed of the data and of the first training.
        reuse: keep the data and encoder checkpoints already in ``out`` (for iterating on
            the pose stage; runs missing from ``out`` are rendered); the report says which
            stages were reused.
        distraction: the level of distraction the data is rendered at (``None``: the
            simulator's defaults); recorded in ``results.json``.
    """
    t0 = time.perf_counter()
    if p.threads:
        torch.set_num_threads(p.threads)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    reused: list[str] = []
    if reuse and (out / "data" / "pretrain" / "manifest.json").is_file():
        reused.append("data")
        rendered = make_data(out, p, seed, missing_only=True, distraction=distraction)
        if rendered:
            log_stage(f"rendered what --reuse found missing: {', '.join(rendered)}", t0)
    else:
        log_stage("rendering data", t0)
        make_data(out, p, seed, distraction=distraction)
    timings["data"] = time.perf_counter() - t0
    pairs = InMemoryPairs(out / "data" / "pretrain")
    frames: dict[Key, PoseFrames] = {}
    for run in RUNS:
        if p.crossfloor:
            frames[("floor", run, "centre")] = PoseFrames(
                out / "data" / "crossfloor", f"{run}/centre"
            )
        for cam in p.camera_list:
            frames[("run", run, cam)] = PoseFrames(out / "data" / "crossrun", f"{run}/{cam}")
    if p.reference:
        start = time.perf_counter()
        for key in list(frames):
            frames[(f"telea_{key[0]}", key[1], key[2])] = telea_frames(frames[key])
        timings["telea"] = time.perf_counter() - start
    fractions = {"fractions": frame_fractions(out / "data" / "crossrun", p.camera_list)}
    if p.crossfloor:
        fractions["fractions_crossfloor"] = frame_fractions(out / "data" / "crossfloor", ["centre"])
    seeds = [seed + k for k in range(p.seeds)]
    per_seed: list[dict[str, Any]] = []
    plots: dict[str, Any] = {}
    for k, s in enumerate(seeds):
        folder = out / "encoders" if k == 0 else out / "encoders" / f"seed{s}"
        ckpts: dict[str, Path] = {}
        for name, blind in (("blind", True), ("nonblind", False)):
            path = folder / f"{name}.ckpt"
            if reuse and path.is_file():
                reused.append(f"encoder_{name}" + ("" if k == 0 else f"_seed{s}"))
                ckpts[name] = path
                continue
            log_stage(f"seed {s}: training the {name} VQ-VAE-2 ({p.vq_steps} steps)", t0)
            start = time.perf_counter()
            ckpts[name] = train_encoder(blind, pairs, p, s, path)
            timings[f"encoder_{name}"] = (
                timings.get(f"encoder_{name}", 0.0) + time.perf_counter() - start
            )
        results, seed_plots = _pose_models(p, frames, ckpts, s, timings, t0)
        per_seed.append(results)
        plots = plots or seed_plots  # the trajectory plots show the first seed
    mean, sd = aggregate(per_seed)
    timings["total"] = time.perf_counter() - t0
    meta = {
        "preset": asdict(p),
        "seed": seed,
        "seeds": seeds,
        "timings_s": {k: round(v, 1) for k, v in timings.items()},
        "reused": reused,
        "machine": f"{platform.machine()} {platform.processor() or ''} torch {torch.__version__}, {torch.get_num_threads()} thread(s)",
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "frames": {
            f"{k[0]}/{k[1]}/{k[2]}": len(v) for k, v in frames.items() if "telea" not in k[0]
        },
        **fractions,
        "distraction": _described(distraction),
    }
    spread = sd if len(seeds) > 1 else None
    doc = write_report(out, mean, plots, meta, spread=spread, per_seed=per_seed)
    log_stage(f"done: {out / 'results.md'}", t0)
    return doc


def _pose_models(
    p: Preset,
    frames: dict[Key, PoseFrames],
    ckpts: dict[str, Path],
    seed: int,
    timings: dict[str, float],
    t0: float,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Tables I-III, the distractor run and the car sensitivity of one training seed.

    The reference model is the non-blind encoder's head on the ``telea_*`` frames (every car
    inpainted), trained and scored on them; the other models see the frames as rendered.
    """
    models = (*MODELS, REFERENCE) if p.reference else MODELS
    encoder_of = {"nonblind": "nonblind", "blind": "blind", REFERENCE: "nonblind"}
    latents: dict[str, dict[Key, LatentFrames]] = {}
    for name, ckpt in ckpts.items():
        enc = PoseRegressionTask(str(ckpt), PoseHead(2 * p.vq_embed_dim)).encoder
        rendered = [k for k in frames if not k[0].startswith("telea_")]
        latents[name] = {k: encode_dataset(frames[k], enc) for k in rendered}
        if name == "nonblind" and p.reference:
            ref = [k for k in frames if k[0].startswith("telea_")]
            latents[REFERENCE] = {k: encode_dataset(frames[k], enc) for k in ref}
    log_stage(f"seed {seed}: latents cached; training the pose models", t0)
    tables = ["table2", "table_d1t3", "table3"]
    results: dict[str, Any] = {
        **({"table1": {}} if p.crossfloor else {}),
        **{t: {} for t in tables},
        "sensitivity": {},
        "rotation": {},
        "crossrun_detail": {},
    }
    plots: dict[str, Any] = {}

    def data_for(model: str, key: Key, training: bool = False) -> Dataset[Any]:
        # Heads train on the frames when they are augmented (the warps must reach the
        # encoder's input) and are scored on the cached latents, which are the same thing.
        if model == REFERENCE:
            key = (f"telea_{key[0]}", key[1], key[2])
        images = model == "posenet" or (training and p.pose_augment)
        return frames[key] if images else latents[model][key]

    def floors_subset(ds: Dataset[Any], floor: int) -> Dataset[Any]:
        fl = ds.items["floor"] if isinstance(ds, LatentFrames) else ds.poses["floor"]  # type: ignore[attr-defined]
        idx = (fl == floor).nonzero().squeeze(1).tolist()
        return torch.utils.data.Subset(ds, idx)

    def train(
        model: str, ds: Dataset[Any], epochs_head: int, epochs_pn: int, storeys: int = 0
    ) -> PoseRegressionTask:
        s = time.perf_counter()
        if model == "posenet":
            task = fit_posenet(ds, epochs_pn, p, seed, storeys)  # type: ignore[arg-type]
        else:
            ckpt = ckpts[encoder_of[model]]
            task = fit_head(ckpt, ds, epochs_head, p, seed, storeys)  # type: ignore[arg-type]
        timings[f"fit_{model}"] = timings.get(f"fit_{model}", 0.0) + time.perf_counter() - s
        return task

    # Table I: cross-floor.
    for model in models if p.crossfloor else ():
        key = ("floor", "D1T1", "centre")
        train_ds = _materialise(floors_subset(data_for(model, key, training=True), 2))
        task = train(model, train_ds, p.head_epochs_floor, p.posenet_epochs_floor)
        seen = _materialise(floors_subset(data_for(model, key), 2))
        row = {"training": pose_errors(*predict(task, seen)[:4]).summary()["median_t2d"]}
        for run in RUNS:
            pt, pq, tt, tq, _ = predict(
                task, floors_subset(data_for(model, ("floor", run, "centre")), 1)
            )
            row[run] = pose_errors(pt, pq, tt, tq).summary()["median_t2d"]
            plots.setdefault(f"crossfloor_{run}_floor1", {"truth": tt, "pred": {}})["pred"][
                model
            ] = pt
        results["table1"][model] = row
        log_stage(f"table I {model}: {json.dumps({k: round(v, 2) for k, v in row.items()})}", t0)
    # Tables II and III and the distractor run D1T3: cross-run, per camera.
    for model in models:
        for cam in p.camera_list:
            # Tables II/III train on every storey: the storey term applies (Table I has one).
            task = train(
                model,
                data_for(model, ("run", "D1T2", cam), training=True),
                p.head_epochs_run,
                p.posenet_epochs_run,
                storeys=p.floors if p.storey_weight > 0 else 0,
            )
            preds = {}
            for table, run in CROSSRUN:
                pt, pq, tt, tq, fl = predict(task, data_for(model, ("run", run, cam)))
                preds[run] = (pt, pq, tt)
                summ = pose_errors(pt, pq, tt, tq).summary()
                results[table].setdefault(model, {})[cam] = summ["median_t"]
                results["rotation"].setdefault(model, {})[f"{run}/{cam}"] = summ["median_rot"]
                storey = ((pt[:, 2] - tt[:, 2]).abs() < 0.5 * CarparkLayout().floor_height).float()
                results["crossrun_detail"].setdefault(model, {})[f"{run}/{cam}"] = {
                    "median_t2d": summ["median_t2d"],
                    "mean_t": summ["mean_t"],
                    "floor_rate": float(storey.mean()),
                }
                if cam == "centre":
                    for k in sorted(set(fl.tolist())):
                        sel = fl == k
                        entry = plots.setdefault(
                            f"crossrun_{run}_centre_floor{k}", {"truth": tt[sel], "pred": {}}
                        )
                        entry["pred"][model] = pt[sel]
            # Only the cars change between D1T1 and D1T3 (same views, light and noise).
            results["sensitivity"].setdefault(model, {})[cam] = pose_change(
                preds["D1T1"], preds["D1T3"]
            )
            log_stage(
                f"seed {seed} tables II/III {model} {cam}: "
                + ", ".join(f"{r} {results[t][model][cam]:.2f} m" for t, r in CROSSRUN)
                + f"; car sensitivity {results['sensitivity'][model][cam]['median_t']:.2f} m",
                t0,
            )
    return results, plots


def _described(distraction: DataChange | None) -> dict[str, Any] | None:
    """The distraction's settings for ``results.json`` (``None``: the simulator's defaults)."""
    if distraction is None:
        return None
    if is_dataclass(distraction) and not isinstance(distraction, type):
        return asdict(distraction)
    return {"name": str(getattr(distraction, "name", type(distraction).__name__))}


def _materialise(ds: Dataset[Any]) -> Dataset[Any]:
    """A :class:`torch.utils.data.Subset` of frames or latents as a stand-alone dataset."""
    assert isinstance(ds, torch.utils.data.Subset)
    base, idx = ds.dataset, torch.tensor(ds.indices, dtype=torch.long)
    if isinstance(base, LatentFrames):
        return LatentFrames(base.latents[idx], {k: v[idx] for k, v in base.items.items()})
    assert isinstance(base, PoseFrames)
    sub = PoseFrames.__new__(PoseFrames)
    sub.__dict__.update(base.__dict__)
    sub.poses = {k: v[idx] for k, v in base.poses.items()}
    sub.files = [base.files[i] for i in idx.tolist()]
    sub.images = [base.images[i] for i in idx.tolist()] if base.images is not None else None
    return sub
