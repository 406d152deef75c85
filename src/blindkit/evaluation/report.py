"""``report.md`` and the per-class PNG grids of ``blindkit evaluate``.

The first table is laid out like the paper's Table IV: per class, one row per approach,
mean L1, MSE and PSNR inside M, each approach marked *(Mask)* when it was given the mask
and *(No Mask)* when not; the best figure of each column is bold. Tables outside M and over
the whole image, latent leakage, the linear and spatial probes and codebook health follow.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

from blindkit.files import shown_text, write_text
from blindkit.images import make_grid, write_png

__all__ = ["GRID_COLUMNS", "grid_columns", "render_report", "save_class_grid", "write_report"]

#: What the columns of a class grid show, left to right.
GRID_COLUMNS = (
    "original x_c",
    "overlaid x_c'",
    "model D(E(x_c')), no mask",
    "OpenCV Telea, given M",
)
#: The column a ``--baseline-ckpt`` adds, before Telea's.
BASELINE_COLUMN = "non-blind VQ-VAE D(E(x_c')), no mask"


def grid_columns(with_baseline: bool) -> tuple[str, ...]:
    """The columns of a class grid, left to right.

    :data:`GRID_COLUMNS`, with the non-blind model's output beside the model's when the
    evaluation has a baseline, so the picture shows whether the rest of the image is kept.
    """
    if not with_baseline:
        return GRID_COLUMNS
    return (*GRID_COLUMNS[:3], BASELINE_COLUMN, GRID_COLUMNS[3])


#: Row order of the tables: mask-given baselines first, the evaluated model last (as the paper).
ROW_ORDER = ("telea", "navier_stokes", "identity", "telea_vqvae", "vqvae_baseline", "model")
_REGION_TITLES = {
    "inside": "Inside the overlaid region M (the paper's Table IV protocol)",
    "outside": "Outside M (what each approach keeps of the rest of the image)",
    "whole": "Whole image",
}


def save_class_grid(columns: Sequence[Tensor], path: str | Path, min_tile: int = 96) -> Path:
    """Write one row per sample, one column per entry of ``columns`` (see :func:`grid_columns`).

    Args:
        columns: ``(N, 3, H, W)`` tensors in ``[0, 1]``, the same N.
        path: the PNG to write.
        min_tile: small images are enlarged (nearest) so a tile is at least this wide.
    """
    n = columns[0].shape[0]
    if any(c.shape[0] != n for c in columns):
        raise ValueError(
            f"grid columns hold different numbers of images: {[c.shape[0] for c in columns]}"
        )
    tiles = torch.stack([c.float().cpu() for c in columns], 1).flatten(0, 1)
    scale = max(1, -(-min_tile // tiles.shape[-1]))
    if scale > 1:
        tiles = F.interpolate(tiles, scale_factor=scale, mode="nearest")
    return write_png(path, make_grid(tiles.clamp(0, 1), nrow=len(columns)))


def _fmt(v: float | None, digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"


def _radius_lines(methods: dict[str, Any]) -> list[str]:
    """One line naming the inpainting radius of the mask-given baselines (it moves their rows)."""
    radii = {m["label"]: m["radius_px"] for m in methods.values() if "radius_px" in m}
    if not radii:
        return []
    shown = ", ".join(f"{label} {r:g} px" for label, r in radii.items())
    return [f"- Inpainting radius (`--inpaint-radius`): {shown}"]


def _label(methods: dict[str, Any], key: str) -> str:
    m = methods[key]
    return f"{m['label']} *({'Mask' if m['uses_mask'] else 'No Mask'})*"


def _ordered(methods: dict[str, Any]) -> list[str]:
    known = [k for k in ROW_ORDER if k in methods]
    return known + sorted(k for k in methods if k not in ROW_ORDER)


def _image_table(metrics: dict[str, Any], region: str) -> list[str]:
    methods = metrics["methods"]
    lines = [
        "| Class | Approach | L1 ↓ | MSE ↓ | PSNR (dB) ↑ | images | skipped |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for cls, c in metrics["classes"].items():
        rows = [(k, c["images"][k][region]) for k in _ordered(methods) if k in c["images"]]
        best: dict[str, float] = {}
        for name, pick in (("l1", min), ("mse", min), ("psnr", max)):
            vals = [r[name] for _, r in rows if r[name] is not None]
            if vals:
                best[name] = pick(vals)
        for i, (key, r) in enumerate(rows):
            cells = []
            for name, digits in (("l1", 3), ("mse", 4), ("psnr", 2)):
                text = _fmt(r[name], digits)
                cells.append(
                    f"**{text}**" if r[name] is not None and r[name] == best.get(name) else text
                )
            label = _label(methods, key)
            label = f"**{label}**" if key == "model" else label
            lines.append(
                f"| {cls if i == 0 else ''} | {label} | {' | '.join(cells)} | {r['n']} | {r['skipped']} |"
            )
    return lines


def _per_network(metrics: dict[str, Any]) -> Iterator[tuple[str, str, dict[str, Any]]]:
    """``(class, network label, leakage entry)`` for every class and every scored network."""
    for cls, c in metrics["classes"].items():
        for key, leak in c["leakage"].items():
            yield cls, metrics["methods"][key]["label"], leak


def _leakage_table(metrics: dict[str, Any]) -> list[str]:
    lines = [
        "Mean |e_c' − e_c| of the quantised maps and the fraction of identical codes, per level "
        "(top grid H/8, bottom grid H/4), with M brought to each grid as the covered fraction "
        "of each cell. A blind encoder has zero difference and all codes identical inside M. "
        "The shift ratio is mean |e_c' − e_c| over the whole latent divided by mean |e_i − e_j| "
        "between different images (0 = blind).",
        "",
        "| Class | Network | level | abs diff in M | abs diff outside | identical in M | "
        "identical outside | mean abs e_c | shift ratio |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for cls, label, leak in _per_network(metrics):
        for level in ("top", "bottom"):
            d, s = leak["latent_abs_diff"][level], leak["identical_codes"][level]
            lines.append(
                f"| {cls} | {label} | {level} | {_fmt(d['inside'], 4)} | "
                f"{_fmt(d['outside'], 4)} | {_fmt(s['inside'])} | {_fmt(s['outside'])} | "
                f"{_fmt(leak['latent_abs_mean'][level], 4)} | "
                f"{_fmt(leak.get('latent_shift_ratio'), 3)} |"
            )
    return lines


def _probe_reading(p: dict[str, Any]) -> str:
    if p["ci_low"] <= 0.5 <= p["ci_high"]:
        return "cannot tell them apart (CI holds 50%)"
    return "tells them apart" if p["ci_low"] > 0.5 else "below chance"


def _probe_row(cls: str, label: str, name: str, p: dict[str, Any]) -> str:
    if p["accuracy"] is None:
        return f"| {cls} | {label} | {name} | n/a | | | | | {p['note']} |"
    features = p["features"]
    if "epochs" in p:
        features += f", {p['epochs']} epochs"
    return (
        f"| {cls} | {label} | {name} | {100 * p['accuracy']:.1f}% | "
        f"{100 * p['ci_low']:.1f}–{100 * p['ci_high']:.1f}% "
        f"({100 * p['confidence']:.0f}% Wilson) | {p['n_test']} / {p['n_train']} | "
        f"{100 * p['train_accuracy']:.1f}% | {features} | {_probe_reading(p)} |"
    )


def _probe_table(metrics: dict[str, Any]) -> list[str]:
    lines = [
        "Classifiers of frozen latents, clean (e_c) or overlaid (e_c'), scored on held-out pairs; "
        "50% means they cannot tell them apart, 100% means the object is plainly in the latent. "
        "Linear: logistic regression on per-channel spatial means and maxima. Spatial: a small "
        "convolutional network on the whole latent (1x1, 3x3, 1x1 convolutions to a logit per "
        "cell, soft maximum over space), which sees an object covering a few cells; both are "
        "scored on the same held-out pairs.",
        "",
        "| Class | Network | probe | held-out accuracy | CI | held-out / train latents "
        "| train accuracy | features | reading |",
        "|---|---|---|---:|---|---:|---:|---|---|",
    ]
    for cls, label, leak in _per_network(metrics):
        lines.append(_probe_row(cls, label, "linear", leak["probe"]))
        if "spatial_probe" in leak:  # files written before it have none
            lines.append(_probe_row(cls, label, "spatial", leak["spatial_probe"]))
    return lines


def _codebook_table(metrics: dict[str, Any]) -> list[str]:
    lines = [
        "| Network | level | codes | perplexity | usage | unused | dead (EMA) | only in x_c' |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for key, levels in metrics["codebook"].items():
        for level, s in levels.items():
            lines.append(
                f"| {metrics['methods'][key]['label']} | {level} | {s['num_codes']} | "
                f"{s['perplexity']:.1f} | {100 * s['usage']:.1f}% | {s['unused_codes']} | "
                f"{s['dead_codes_ema']} | {s['codes_only_in_overlay']} |"
            )
    return lines


#: How far below the non-blind baseline the model may fall outside M and still count as
#: "as good an encoder everywhere except the class" (``docs/blindness.md``).
OUTSIDE_TOLERANCE_DB = 1.0


def _collapse_verdict(cls: str, c: dict[str, Any]) -> list[str]:
    """One line: is the model within OUTSIDE_TOLERANCE_DB of the baseline outside M?"""
    images = c["images"]
    if "vqvae_baseline" not in images:
        return []
    model = images["model"]["outside"]["psnr"]
    base = images["vqvae_baseline"]["outside"]["psnr"]
    if model is None or base is None:
        return []
    gap = model - base
    ok = gap >= -OUTSIDE_TOLERANCE_DB
    verdict = (
        f"within {OUTSIDE_TOLERANCE_DB:g} dB of the non-blind baseline outside M"
        if ok
        else f"**not** within {OUTSIDE_TOLERANCE_DB:g} dB of the non-blind baseline outside M "
        "(it reconstructs what it should keep worse: a sign of collapse, see docs/blindness.md)"
    )
    return [
        f"**{cls}**: the model is {verdict}: {model:.2f} dB vs {base:.2f} dB ({gap:+.2f} dB).",
        "",
    ]


def render_report(metrics: dict[str, Any], grid_files: dict[str, Path] | None = None) -> str:
    """The Markdown text of ``report.md`` for a metrics dict."""
    data = metrics["data"]
    lines = [
        "# Blindness report",
        "",
        f"- Checkpoint: `{metrics['checkpoint']}`",
        f"- Non-blind baseline: `{metrics['baseline_checkpoint']}`"
        if metrics["baseline_checkpoint"]
        else "- Non-blind baseline: not given",
        f"- Data: {data['source'].replace('_', ' ')} `{data['path']}`, {data['n_images']} images "
        f"of {data['size'][0]}x{data['size'][1]} px, classes: {', '.join(metrics['classes'])}",
        f"- Created {metrics['created']} on {metrics['machine']}",
        f"- Images in [{metrics['data_range'][0]:g}, {metrics['data_range'][1]:g}]; PSNR uses peak "
        f"{metrics['data_range'][1]:g} and is capped at {metrics['psnr_cap_db']:g} dB; each "
        "figure is the mean over images of a per-image figure normalised by the region's area; "
        f"images whose region covers < {metrics['min_mask_area']:g} px are skipped (counted).",
        *_radius_lines(metrics["methods"]),
        "",
    ]
    for cls, c in metrics["classes"].items():
        s = c["summary"]
        if s["model_minus_telea_psnr_db"] is not None:
            verdict = "beats" if s["model_beats_telea"] else "does not beat"
            lines.append(
                f"**{cls}**: the model without a mask {verdict} Telea with the mask inside M: "
                f"{s['psnr_inside_model']:.2f} dB vs {s['psnr_inside_telea']:.2f} dB "
                f"({s['model_minus_telea_psnr_db']:+.2f} dB)."
            )
            lines.append("")
        lines += _collapse_verdict(cls, c)
    for region in ("inside", "outside", "whole"):
        lines += [f"## {_REGION_TITLES[region]}", "", *_image_table(metrics, region), ""]
    lines += ["## Latent leakage", "", *_leakage_table(metrics), ""]
    lines += ["### Linear probe and spatial probe: can a classifier tell e_c from e_c'?", ""]
    lines += [*_probe_table(metrics), ""]
    lines += ["## Codebook health", "", *_codebook_table(metrics), ""]
    if grid_files:
        cols = grid_columns("vqvae_baseline" in metrics["methods"])
        lines += ["## Examples", "", "Columns: " + "; ".join(cols) + ".", ""]
        for cls, path in grid_files.items():
            lines += [f"![{cls}]({path.name})", ""]
    return "\n".join(lines).rstrip() + "\n"


def write_report(
    metrics: dict[str, Any], path: str | Path, grid_files: dict[str, Path] | None = None
) -> Path:
    r"""Write :func:`render_report` to ``path`` (UTF-8; replaced atomically if it exists).

    A file name in the metrics that is not UTF-8 is written as ``\xNN`` (its printable form).

    Raises:
        FileError: the file cannot be written (naming it and the OS's reason).
    """
    text = shown_text(render_report(metrics, grid_files))
    return write_text(Path(path), text, overwrite=True)
