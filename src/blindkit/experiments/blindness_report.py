"""``results.md`` / ``results.json`` and the pictures of ``blindkit experiment blindness``."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

__all__ = ["aggregate", "save_picture", "write_results"]

#: Figures averaged over seeds, in the order of the table.
_FIGURES = (
    "psnr_inside",
    "telea_inside",
    "navier_stokes_inside",
    "identity_inside",
    "nonblind_inside",
    "reference_inside",
    "removal_share",
    "psnr_outside",
    "nonblind_outside",
    "psnr_whole",
    "perplexity_top",
    "perplexity_bottom",
    "nonblind_perplexity_top",
    "nonblind_perplexity_bottom",
    "usage_top",
    "usage_bottom",
    "nonblind_usage_top",
    "nonblind_usage_bottom",
    "shift_ratio",
    "nonblind_shift_ratio",
    "reference_shift_ratio",
    "probe",
    "nonblind_probe",
    "spatial_probe",
    "nonblind_spatial_probe",
    "reference_spatial_probe",
    "loss_l_end_over_min",
    "wall_s",
    "nonblind_wall_s",
)


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return None, None
    m = sum(vals) / len(vals)
    sd = math.sqrt(sum((v - m) ** 2 for v in vals) / (len(vals) - 1)) if len(vals) > 1 else 0.0
    return m, sd


def _widest_halfwidth(rows: list[dict[str, Any]], key: str) -> float | None:
    """Half the widest interval ``rows[i][key]`` over seeds (``None`` without one)."""
    ci = [r[key] for r in rows if r.get(key) and r[key][0] is not None]
    return max((hi - lo) / 2 for lo, hi in ci) if ci else None


def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean and standard deviation over seeds of each (dataset, evaluation set, variant)."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["dataset"], r["eval_set"], r["variant"]), []).append(r)
    out = []
    for (ds, es, v), rs in groups.items():
        agg: dict[str, Any] = {"dataset": ds, "eval_set": es, "variant": v, "n_seeds": len(rs)}
        for f in _FIGURES:
            m, sd = _mean_std([r.get(f) for r in rs])  # type: ignore[misc]
            agg[f], agg[f"{f}_std"] = m, sd
        for probe in ("probe", "spatial_probe"):
            agg[f"{probe}_ci_halfwidth"] = _widest_halfwidth(rs, f"{probe}_ci")
            agg[f"{probe}_n_test"] = min((r.get(f"{probe}_n_test") or 0) for r in rs)
        out.append(agg)
    return out


def _pm(a: Mapping[str, Any], key: str, digits: int = 2, scale: float = 1.0) -> str:
    m, sd = a.get(key), a.get(f"{key}_std")
    if m is None:
        return "n/a"
    text = f"{m * scale:.{digits}f}"
    if sd and a.get("n_seeds", 1) > 1:
        text += f" ± {sd * scale:.{digits}f}"
    return text


def _diff(a: Mapping[str, Any], x: str, y: str) -> str:
    if a.get(x) is None or a.get(y) is None:
        return "n/a"
    return f"{a[x] - a[y]:+.2f}"


def _ratio(a: Mapping[str, Any], x: str, y: str) -> str:
    if a.get(x) is None or not a.get(y):
        return "n/a"
    return f"{a[x] / a[y]:.2f}"


def render_results(results: dict[str, Any]) -> str:
    """The Markdown of ``results.md``."""
    p = results["preset"]
    lines = [
        "# Blindness ablation",
        "",
        f"Written by `blindkit experiment blindness --preset {p['name']}` on {results['date']}"
        f"; {p['steps']} steps per training at {p['image_size']} px, batch {p['batch_size']}, "
        f"{results['seeds']} seed(s) (mean ± standard deviation over seeds). PSNR in dB "
        "against the clean image x_c, on held-out images only; the blind model and the "
        "non-blind model get no mask, Telea and Navier–Stokes get M.",
        "",
        "Variants:",
        "",
        *[f"- `{k}`: {v}" for k, v in results["variants"].items()],
        "",
        "| dataset | eval set | variant | in M | Telea (M) | NS (M) | identity | non-blind in M "
        "| Telea→non-blind in M | removal share | in − Telea | in − non-blind | outside M | non-blind outside | out − non-blind | "
        "whole | shift ratio (non-blind; Telea→non-blind) | probe % (non-blind) | ±CI "
        "| spatial probe % (non-blind; Telea→non-blind) | ±CI | perplexity top/bottom "
        "blind÷non-blind | usage top/bottom blind÷non-blind | L_l end/min | train s |",
        "|---|---|---|" + "---:|" * 22,
    ]
    for a in aggregate(results["rows"]):
        ci, sci = a.get("probe_ci_halfwidth"), a.get("spatial_probe_ci_halfwidth")
        lines.append(
            f"| {a['dataset']} | {a['eval_set']} | `{a['variant']}` | {_pm(a, 'psnr_inside')} | "
            f"{_pm(a, 'telea_inside')} | {_pm(a, 'navier_stokes_inside')} | "
            f"{_pm(a, 'identity_inside')} | {_pm(a, 'nonblind_inside')} | "
            f"{_pm(a, 'reference_inside')} | {_pm(a, 'removal_share')} | "
            f"{_diff(a, 'psnr_inside', 'telea_inside')} | "
            f"{_diff(a, 'psnr_inside', 'nonblind_inside')} | {_pm(a, 'psnr_outside')} | "
            f"{_pm(a, 'nonblind_outside')} | {_diff(a, 'psnr_outside', 'nonblind_outside')} | "
            f"{_pm(a, 'psnr_whole')} | {_pm(a, 'shift_ratio', 3)} "
            f"({_pm(a, 'nonblind_shift_ratio', 3)}; {_pm(a, 'reference_shift_ratio', 3)}) | "
            f"{_pm(a, 'probe', 1, 100)} "
            f"({_pm(a, 'nonblind_probe', 1, 100)}) | "
            f"{'n/a' if ci is None else f'{100 * ci:.1f}'} | "
            f"{_pm(a, 'spatial_probe', 1, 100)} "
            f"({_pm(a, 'nonblind_spatial_probe', 1, 100)}; "
            f"{_pm(a, 'reference_spatial_probe', 1, 100)}) | "
            f"{'n/a' if sci is None else f'{100 * sci:.1f}'} | "
            f"{_ratio(a, 'perplexity_top', 'nonblind_perplexity_top')} / "
            f"{_ratio(a, 'perplexity_bottom', 'nonblind_perplexity_bottom')} | "
            f"{_ratio(a, 'usage_top', 'nonblind_usage_top')} / "
            f"{_ratio(a, 'usage_bottom', 'nonblind_usage_bottom')} | "
            f"{_pm(a, 'loss_l_end_over_min', 1)} | {_pm(a, 'wall_s', 0)} |"
        )
    lines += [
        "",
        "Shift ratio: mean |e(x_c') − e(x_c)| over mean |e(x_i) − e(x_j)| between different "
        "held-out images (0 = blind). Telea→non-blind: the non-blind model fed Telea's "
        "mask-given inpainting of x_c', i.e. what a blind encoder exactly as good as Telea "
        "would score (its shift ratio is the floor that such an encoder reaches). Removal share: "
        "(in M − non-blind in M) / (Telea→non-blind in M − non-blind in M), 1 = as blind "
        "as mask-given inpainting. Probe: a linear classifier telling e_c from e_c' on "
        "held-out pairs (50 % = blind; pairs of one background kept on one side), with the "
        "half-width of its 95 % Wilson interval (the widest seed's). Spatial probe: a small "
        "convolutional classifier of the whole latent on the same held-out pairs, which sees "
        "an object covering a few latent cells (the linear probe reads per-channel means and "
        "maxima and can miss it). L_l end/min: the last 50-step window mean of "
        "L_l over its smallest (runaway when large).",
        "",
    ]
    for pic in results.get("pictures", []):
        lines += [f"![{pic}]({pic})", ""]
    return "\n".join(lines)


def write_results(out: Path, results: dict[str, Any]) -> None:
    """Write ``results.json`` (rows per seed plus the aggregate) and ``results.md``."""
    out.mkdir(parents=True, exist_ok=True)
    results["pictures"] = sorted(q.name for q in out.glob("*.png"))
    doc = {**results, "aggregate": aggregate(results["rows"])}
    (out / "results.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "results.md").write_text(render_results(results))


@torch.no_grad()
def save_picture(
    set_dir: Path, blind: Mapping[str, Path], nonblind: Path, path: Path, n: int = 6
) -> Path:
    """Columns: x_c, x_c', each blind variant's D(E(x_c')) (no mask), Telea (M), non-blind."""
    from blindkit.checkpoint import load_vqvae
    from blindkit.data.overlay_set import OverlaySet
    from blindkit.evaluation.baselines import OpenCVInpainter
    from blindkit.evaluation.report import save_class_grid

    ds = OverlaySet(set_dir)
    idx = torch.linspace(0, len(ds) - 1, min(n, len(ds))).round().long().tolist()
    items = [ds[i] for i in idx]
    x_c = torch.stack([it["image"] for it in items])
    x_o = torch.stack([it["overlay"] for it in items])
    m = torch.stack([it["overlay_mask"] for it in items])
    cols = [x_c, x_o]
    for ckpt in blind.values():
        net = load_vqvae(ckpt).eval()
        cols.append(net(x_o, update=False)[0].float().clamp(0, 1))
    cols.append(OpenCVInpainter("telea", 3.0)(x_o, m).float())
    net = load_vqvae(nonblind).eval()
    cols.append(net(x_o, update=False)[0].float().clamp(0, 1))
    return save_class_grid(cols, path)
