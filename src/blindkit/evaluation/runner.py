"""``evaluate``: how blind is a checkpoint, in figures to set beside the paper's Table IV.

For every class of the evaluation images, and on the very same images for every row:

* **image metrics** (:mod:`~blindkit.evaluation.metrics`) of each restoration of ``x_c``
  from ``x_c'`` against ``x_c``, inside M (the paper's protocol), outside M and over the
  whole image. Rows: the model, ``D(E(x_c'))`` *without* the mask; identity (``x_c'``);
  OpenCV Telea and Navier-Stokes inpainting *given* the mask; and the non-blind VQ-VAE
  (no mask) when its checkpoint is given; and then the **reference** ``D(E(Telea(x_c', M)))``
  of that non-blind network fed the Telea inpainting: what a blind encoder exactly as good as
  mask-given inpainting would score on every figure, the latent shift ratio included;
* **latent leakage** (:mod:`~blindkit.evaluation.leakage`), a **linear probe**
  (:mod:`~blindkit.evaluation.probe`) and a **spatial probe**
  (:mod:`~blindkit.evaluation.spatial_probe`) for each network;
* **codebook health** (:mod:`~blindkit.evaluation.codebook`) over the whole set.

The result is a dict following :data:`~blindkit.evaluation.schema.METRICS_SCHEMA`; with
``out_dir`` it is also written as ``metrics.json`` next to ``report.md`` and one PNG grid
per class.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from blindkit.checkpoint import load_vqvae
from blindkit.evaluation.baselines import IdentityRestorer, OpenCVInpainter, Restorer
from blindkit.evaluation.codebook import CodebookCounter
from blindkit.evaluation.leakage import LatentLeakage
from blindkit.evaluation.metrics import DATA_RANGE, PSNR_CAP_DB, RegionMetrics
from blindkit.evaluation.probe import Pooling, ProbeFeatures
from blindkit.evaluation.report import save_class_grid, write_report
from blindkit.evaluation.schema import METRICS_VERSION, validate
from blindkit.evaluation.sources import (
    EvalSource,
    EvaluationError,
    overlay_set_sources,
    recipe_sources,
)
from blindkit.evaluation.spatial_probe import SPATIAL_FEATURES, SpatialProbeLatents
from blindkit.files import file_error, os_reason, shown, write_text
from blindkit.models.vqvae2 import VQVAE2, VQVAE2Encoding
from blindkit.outputs import move_into, sibling

__all__ = ["REFERENCE_KEY", "EvaluationError", "evaluate", "machine_description"]

MODEL_KEY, BASELINE_KEY = "model", "vqvae_baseline"
#: The non-blind network fed Telea's mask-given inpainting: a blind encoder as good as Telea.
REFERENCE_KEY = "telea_vqvae"
_REFERENCE_INPUT = "telea"


def machine_description(device: str | torch.device = "cpu") -> str:
    """One line naming the machine the figures were measured on."""
    cpu = platform.processor() or platform.machine()
    dev = str(device)
    if dev.startswith("cuda") and torch.cuda.is_available():
        dev = f"{dev} ({torch.cuda.get_device_name(torch.device(dev))})"
    return (
        f"{platform.system()} {platform.machine()}, {cpu}, {os.cpu_count()} CPU threads, "
        f"torch {torch.__version__}, device {dev}"
    )


@dataclass
class _ClassState:
    """What is accumulated over the batches of one class (the figures in torchmetrics Metrics)."""

    images: dict[str, RegionMetrics]
    leakage: dict[str, LatentLeakage]
    features: dict[str, ProbeFeatures]
    latents: dict[str, SpatialProbeLatents]  # empty without the spatial probe
    grid: list[list[Tensor]] = field(default_factory=list)  # one list per column
    n_images: int = 0


def _method_table(
    nets: dict[str, VQVAE2], restorers: list[Restorer], reference: bool
) -> dict[str, Any]:
    labels = {MODEL_KEY: "Model", BASELINE_KEY: "Non-blind VQ-VAE"}
    table: dict[str, Any] = {
        k: {"label": labels[k], "uses_mask": False, "kind": "model"} for k in nets
    }
    if reference:
        table[REFERENCE_KEY] = {
            "label": "Telea (M), then non-blind VQ-VAE",
            "uses_mask": True,
            "kind": "reference",
        }
    for r in restorers:
        table[r.key] = {"label": r.label, "uses_mask": r.uses_mask, "kind": "baseline"}
        radius = getattr(r, "radius", None)
        if isinstance(radius, (int, float)):
            table[r.key]["radius_px"] = float(radius)  # moves the row: recorded with it
    return table


@torch.no_grad()
def _run_class(
    source: EvalSource,
    nets: dict[str, VQVAE2],
    restorers: list[Restorer],
    counters: dict[str, CodebookCounter],
    device: torch.device,
    min_area: float,
    pooling: Pooling,
    grid_images: int,
    progress: bool,
    reference: bool,
    spatial: bool,
) -> _ClassState:
    from blindkit.progress import bar as progress_bar

    encoders = [*nets, *([REFERENCE_KEY] if reference else [])]
    keys = [*encoders, *(r.key for r in restorers)]
    state = _ClassState(
        images={k: RegionMetrics(min_area, DATA_RANGE).to(device) for k in keys},
        leakage={k: LatentLeakage(min_area).to(device) for k in encoders},
        features={k: ProbeFeatures(pooling).to(device) for k in encoders},
        latents={k: SpatialProbeLatents().to(device) for k in encoders} if spatial else {},
    )
    for x_c, x_o, m in progress_bar(
        source.batches(),
        total=len(source) or None,
        desc=f"evaluate {source.class_name}",
        unit="batch",
        disable=not progress,
    ):
        x_c, x_o, m = (t.to(device=device, dtype=torch.float32) for t in (x_c, x_o, m))
        if x_c.shape[-1] % 8 or x_c.shape[-2] % 8:
            raise EvaluationError(
                f"class {source.class_name!r}: images are {tuple(x_c.shape[-2:])}; the VQ-VAE-2 "
                "needs sides divisible by 8 (write the overlay set at such a size)"
            )
        outputs: dict[str, Tensor] = {}
        clean: dict[str, VQVAE2Encoding] = {}
        for key, net in nets.items():
            recon, enc_o = net(x_o, update=False)
            enc_c = clean[key] = net.encode(x_c, update=False)
            outputs[key] = recon.float().clamp(0, 1)
            state.leakage[key].update(enc_c, enc_o, m)
            counters[key].update(enc_c, enc_o)
            state.features[key].update(enc_c.latent(), enc_o.latent())
            if spatial:
                state.latents[key].update(enc_c.latent(), enc_o.latent())
        for r in restorers:
            outputs[r.key] = r(x_o, m)
        if reference:  # the non-blind network on what mask-given inpainting restored
            recon, enc_r = nets[BASELINE_KEY](outputs[_REFERENCE_INPUT], update=False)
            outputs[REFERENCE_KEY] = recon.float().clamp(0, 1)
            enc_c = clean[BASELINE_KEY]
            state.leakage[REFERENCE_KEY].update(enc_c, enc_r, m)
            state.features[REFERENCE_KEY].update(enc_c.latent(), enc_r.latent())
            if spatial:
                state.latents[REFERENCE_KEY].update(enc_c.latent(), enc_r.latent())
        for key, pred in outputs.items():
            state.images[key].update(pred, x_c, m)
        have = sum(t.shape[0] for t in state.grid[0]) if state.grid else 0
        if have < grid_images:
            take = grid_images - have
            # the columns of grid_columns(): the non-blind output beside the model's, if given
            base = [outputs[BASELINE_KEY]] if BASELINE_KEY in outputs else []
            cols = (x_c, x_o, outputs[MODEL_KEY], *base, outputs["telea"])
            state.grid = state.grid or [[] for _ in cols]
            for col, t in zip(state.grid, cols, strict=True):
                col.append(t[:take].cpu())
        state.n_images += x_c.shape[0]
    if state.n_images == 0:
        raise EvaluationError(f"class {source.class_name!r} has no images to evaluate")
    return state


def _untrained(features: str, note: str) -> dict[str, Any]:
    """A probe entry without figures; ``note`` says why."""
    return {
        "accuracy": None,
        "ci_low": None,
        "ci_high": None,
        "confidence": 0.95,
        "correct": None,
        "n_test": 0,
        "n_train": 0,
        "train_accuracy": None,
        "features": features,
        "note": note,
    }


def _probe(state: _ClassState, key: str, pooling: Pooling, seed: int) -> dict[str, Any]:
    try:
        res = state.features[key].fit(seed=seed)
    except ValueError as exc:
        return _untrained(pooling, f"probe not trained: {exc}")
    return {**res.as_dict(), "note": None}


def _spatial_probe(state: _ClassState, key: str, pooling: Pooling, seed: int) -> dict[str, Any]:
    """The spatial probe, on the linear probe's held-out pairs (same grouping features)."""
    if key not in state.latents:
        return {**_untrained(SPATIAL_FEATURES, "spatial probe not run"), "epochs": 0}
    try:
        res = state.latents[key].fit(seed=seed, split_on=pooling)
    except ValueError as exc:
        return {**_untrained(SPATIAL_FEATURES, f"probe not trained: {exc}"), "epochs": 0}
    return {**res.as_dict(), "note": None}


def _summary(images: dict[str, Any]) -> dict[str, Any]:
    model = images[MODEL_KEY]["inside"]["psnr"]
    telea = images["telea"]["inside"]["psnr"]
    diff = None if model is None or telea is None else model - telea
    return {
        "psnr_inside_model": model,
        "psnr_inside_telea": telea,
        "model_minus_telea_psnr_db": diff,
        "model_beats_telea": None if diff is None else diff > 0,
    }


def _check_channels(
    nets: dict[str, tuple[VQVAE2, Any]], sources: list[EvalSource], data: str
) -> None:
    """Refuse, before any work, images whose channels a network does not take.

    Raises:
        EvaluationError: names the checkpoint, the images and both channel counts.
    """
    for net, path in nets.values():
        for source in sources:
            if source.channels is not None and source.channels != net.in_channels:
                raise EvaluationError(
                    f"{shown(path)}: the network takes {net.in_channels}-channel images; "
                    f"{shown(data)} holds {source.channels}-channel images"
                )


def evaluate(
    ckpt: str | Path,
    overlay_set: str | Path | None = None,
    baseline_ckpt: str | Path | None = None,
    out_dir: str | Path | None = None,
    config: str | Path | None = None,
    batch_size: int = 16,
    device: str = "cpu",
    max_images: int | None = None,
    probe_pooling: Pooling = "mean-max",
    probe_seed: int = 0,
    inpaint_radius: float = 3.0,
    min_mask_area: float = 1.0,
    grid_images: int = 6,
    progress: bool = True,
    reference: bool = True,
    spatial_probe: bool = True,
) -> dict[str, Any]:
    """Score the blindness of a checkpoint against mask-given inpainting.

    Args:
        ckpt: the checkpoint to evaluate (a ``BlindTask``, or any blindkit VQ task).
        overlay_set: a fixed overlay set folder (``manifest.json`` + PNGs).
        baseline_ckpt: optional non-blind ``VQVAETask`` checkpoint, scored on the same images.
        out_dir: where to write ``metrics.json``, ``report.md`` and ``grid_<class>.png``;
            ``None`` writes nothing.
        config: a recipe whose ``data`` node's validation split is evaluated instead of an
            overlay set (exactly one of ``overlay_set`` and ``config``).
        batch_size: images per forward pass (overlay sets; a recipe keeps its own).
        device: torch device for the networks.
        max_images: evaluate at most this many images per class.
        probe_pooling: latent features of the probe (see :func:`probe_features`).
        probe_seed: seed of the probe's train / held-out split.
        inpaint_radius: OpenCV inpainting radius in pixels.
        min_mask_area: images whose region covers fewer pixels than this are skipped for
            that region (and counted in ``skipped``).
        grid_images: rows of each class's PNG grid.
        progress: progress bars on stderr.
        reference: with ``baseline_ckpt``, also score the non-blind network fed Telea's
            mask-given inpainting of ``x_c'`` (key ``telea_vqvae``): the figures of a blind
            encoder exactly as good as Telea, the floor of the latent shift ratio included.
        spatial_probe: also train the spatial probe (:mod:`~blindkit.evaluation.spatial_probe`)
            on each network's whole latents (kept in memory until the class is scored);
            ``False`` records it as not run.

    Returns:
        The metrics dict (schema: :data:`~blindkit.evaluation.schema.METRICS_SCHEMA`).

    Raises:
        EvaluationError: bad inputs, naming the file, key or class.
        blindkit.checkpoint.CheckpointError: an unreadable checkpoint.
    """
    if (overlay_set is None) == (config is None):
        raise EvaluationError("give exactly one of overlay_set (a folder) and config (a recipe)")
    dev = torch.device(device)
    nets = {MODEL_KEY: load_vqvae(ckpt, map_location=dev)}
    if baseline_ckpt is not None:
        nets[BASELINE_KEY] = load_vqvae(baseline_ckpt, map_location=dev)
    for net in nets.values():
        net.to(dev).eval()
    if overlay_set is not None:
        sources, data_info = overlay_set_sources(overlay_set, batch_size, max_images)
    else:
        assert config is not None
        sources, data_info = recipe_sources(config, max_images)
    given = {MODEL_KEY: ckpt, BASELINE_KEY: baseline_ckpt}
    _check_channels({k: (net, given[k]) for k, net in nets.items()}, sources, data_info["path"])
    restorers: list[Restorer] = [
        IdentityRestorer(),
        OpenCVInpainter("telea", inpaint_radius),
        OpenCVInpainter("navier_stokes", inpaint_radius),
    ]
    reference = reference and BASELINE_KEY in nets
    counters = {k: CodebookCounter(net) for k, net in nets.items()}
    classes: dict[str, Any] = {}
    grids: dict[str, list[list[Tensor]]] = {}
    for source in sources:
        st = _run_class(
            source,
            nets,
            restorers,
            counters,
            dev,
            min_mask_area,
            probe_pooling,
            grid_images,
            progress,
            reference,
            spatial_probe,
        )
        images = {
            k: {r: mm.as_dict() for r, mm in acc.compute().items()} for k, acc in st.images.items()
        }
        classes[source.class_name] = {
            "n_images": st.n_images,
            "images": images,
            "leakage": {
                k: {
                    **acc.compute(),
                    "probe": _probe(st, k, probe_pooling, probe_seed),
                    "spatial_probe": _spatial_probe(st, k, probe_pooling, probe_seed),
                }
                for k, acc in st.leakage.items()
            },
            "summary": _summary(images),
        }
        grids[source.class_name] = st.grid
    metrics: dict[str, Any] = {
        "blindkit_metrics": METRICS_VERSION,
        "created": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
        "machine": machine_description(dev),
        "checkpoint": str(ckpt),
        "baseline_checkpoint": None if baseline_ckpt is None else str(baseline_ckpt),
        "data": {**data_info, "n_images": sum(c["n_images"] for c in classes.values())},
        "data_range": [0.0, DATA_RANGE],
        "psnr_cap_db": PSNR_CAP_DB,
        "min_mask_area": float(min_mask_area),
        "methods": _method_table(nets, restorers, reference),
        "classes": classes,
        "codebook": {k: c.summary() for k, c in counters.items()},
    }
    validate(metrics)
    if out_dir is not None:
        write_outputs(metrics, grids, out_dir)
    return metrics


def write_outputs(
    metrics: dict[str, Any], grids: dict[str, list[list[Tensor]]], out_dir: str | Path
) -> dict[str, Path]:
    """Write ``metrics.json``, the per-class grids and ``report.md`` into ``out_dir``.

    They are written into a sibling folder first and moved in when complete (replacing the
    same files of an earlier run; other files are kept), so an interruption leaves the old
    results intact.
    """
    target = Path(out_dir)
    try:
        tmp = sibling(target, "writing")
    except OSError as exc:
        raise file_error(f"cannot write into {shown(target)}: {os_reason(exc)}", exc) from exc
    try:
        written = _write_outputs(metrics, grids, tmp)
        move_into(tmp, target, [p.name for p in written.values()] + _grid_names(written, tmp))
    except OSError as exc:  # named at its final place, not in the staging folder
        failed = getattr(exc, "path", None) or getattr(exc, "filename", None)
        name = Path(os.fsdecode(failed)).name if failed else ""
        where = target / name if name and not name.startswith(".") else target
        raise file_error(f"cannot write {shown(where)}: {os_reason(exc)}", exc) from exc
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {k: target / p.name for k, p in written.items()}


def _grid_names(written: dict[str, Path], folder: Path) -> list[str]:
    names = {p.name for p in written.values()}
    return sorted(p.name for p in folder.glob("grid_*.png") if p.name not in names)


def _write_outputs(
    metrics: dict[str, Any], grids: dict[str, list[list[Tensor]]], out: Path
) -> dict[str, Path]:
    paths = {"metrics": out / "metrics.json"}
    text = json.dumps(metrics, indent=2, allow_nan=False) + "\n"
    paths["metrics"] = write_text(paths["metrics"], text, overwrite=True)
    grid_files: dict[str, Path] = {}
    for name, cols in grids.items():
        if cols and cols[0]:
            grid_files[name] = save_class_grid(
                [torch.cat(c) for c in cols], out / f"grid_{_safe(name)}.png"
            )
    paths["report"] = write_report(metrics, out / "report.md", grid_files)
    return paths


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name) or "class"
