"""``blindkit evaluate``: score the blindness of a checkpoint (metrics.json, report.md, grids)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from blindkit.cli.messages import report
from blindkit.cli.options import (
    add_no_progress,
    add_overwrite,
    command_parser,
    device,
    float_above,
    int_in_range,
    output_folder,
)
from blindkit.files import os_reason, shown
from blindkit.outputs import clean_stale, existing_outputs

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``blindkit evaluate``."""
    p = command_parser(
        "evaluate",
        "Score a checkpoint against mask-given inpainting on a fixed overlay set (the "
        "paper's Table IV protocol: L1/MSE/PSNR inside M), with latent leakage, a linear "
        "and a spatial probe and codebook health. Writes OUT/metrics.json, OUT/report.md and "
        "OUT/grid_<class>.png.",
    )
    p.add_argument("--ckpt", required=True, help="checkpoint to evaluate (BlindTask or VQVAETask)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--overlay-set", help="fixed overlay set folder (blindkit data overlay-set)")
    src.add_argument("--config", help="recipe whose data's validation split is evaluated instead")
    p.add_argument("--baseline-ckpt", help="non-blind VQ-VAE checkpoint scored on the same images")
    p.add_argument("--out", required=True, type=output_folder, help="output folder")
    p.add_argument(
        "--batch-size", type=int_in_range(1), default=16, help="images per forward pass (16)"
    )
    p.add_argument("--device", type=device, default="cpu", help="torch device (cpu)")
    p.add_argument("--max-images", type=int_in_range(1), help="at most this many images per class")
    p.add_argument(
        "--probe-features",
        choices=("mean-max", "flatten"),
        default="mean-max",
        help="latent features of the linear probe (mean-max)",
    )
    p.add_argument("--probe-seed", type=int, default=0, help="seed of the probes' split (0)")
    p.add_argument(
        "--no-spatial-probe",
        action="store_true",
        help="do not train the spatial probe (a small convolutional classifier of the whole "
        "latents, which are kept in memory for it)",
    )
    p.add_argument(
        "--inpaint-radius", type=float_above(0), default=3.0, help="OpenCV radius in px (3)"
    )
    p.add_argument(
        "--grid-images", type=int_in_range(0), default=6, help="rows of each class grid (6)"
    )
    p.add_argument(
        "--no-reference",
        action="store_true",
        help="with --baseline-ckpt, do not score the reference (the non-blind model fed "
        "Telea's mask-given inpainting: a blind encoder as good as Telea)",
    )
    add_overwrite(p, "the results of an earlier run in OUT")
    add_no_progress(p)
    return p


#: The files ``evaluate`` writes into ``--out``.
OUTPUTS = ("metrics.json", "report.md", "grid_*.png")


def _db(value: float | None) -> str:
    return "n/a (no non-empty mask)" if value is None else f"{value:.2f} dB"


def _probe(p: dict[str, Any] | None) -> str:
    """A probe's held-out accuracy and its interval, or ``n/a``."""
    if p is None or p["accuracy"] is None:
        return "n/a"
    return (
        f"{100 * p['accuracy']:.1f}% ({100 * p['confidence']:.0f}% CI "
        f"{100 * p['ci_low']:.1f}-{100 * p['ci_high']:.1f}%)"
    )


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit evaluate``; returns the exit status."""
    args = build_parser().parse_args(list(argv))
    from blindkit.errors import BlindkitError
    from blindkit.evaluation import evaluate

    inputs = [args.ckpt, args.baseline_ckpt, args.overlay_set, args.config]
    out = Path(args.out).resolve()
    for given in filter(None, inputs):
        source = Path(given).resolve()
        if source == out:
            return report(
                "blindkit evaluate", f"--out {shown(args.out)} is the input {shown(given)}"
            )
    existing = existing_outputs(args.out, OUTPUTS)
    if existing and not args.overwrite:  # before any work
        return report(
            "blindkit evaluate",
            f"{shown(existing[0])} already exists (results of an earlier run in --out); "
            "choose a new folder or pass --overwrite to replace them",
        )
    clean_stale("blindkit evaluate", args.out)  # what a killed run left beside --out
    try:
        metrics = evaluate(
            args.ckpt,
            overlay_set=args.overlay_set,
            baseline_ckpt=args.baseline_ckpt,
            out_dir=args.out,
            config=args.config,
            batch_size=args.batch_size,
            device=args.device,
            max_images=args.max_images,
            probe_pooling=args.probe_features,
            probe_seed=args.probe_seed,
            inpaint_radius=args.inpaint_radius,
            grid_images=args.grid_images,
            progress=not args.no_progress,
            reference=not args.no_reference,
            spatial_probe=not args.no_spatial_probe,
        )
    except BlindkitError as exc:  # checkpoints, data, evaluation: one line
        return report("blindkit evaluate", exc)
    except OSError as exc:
        return report("blindkit evaluate", f"cannot write {shown(args.out)}: {os_reason(exc)}", exc)
    for name, c in metrics["classes"].items():
        s = c["summary"]
        leak = c["leakage"]["model"]
        print(
            f"{name}: PSNR inside M, model (no mask) {_db(s['psnr_inside_model'])} vs "
            f"Telea (mask) {_db(s['psnr_inside_telea'])}; probe accuracy: linear "
            f"{_probe(leak['probe'])}, spatial {_probe(leak.get('spatial_probe'))}"
        )
        if "telea_vqvae" in c["leakage"]:
            ref = c["images"]["telea_vqvae"]["inside"]["psnr"]
            ratio = {k: c["leakage"][k].get("latent_shift_ratio") for k in ("model", "telea_vqvae")}
            ratios = {k: "n/a" if v is None else f"{v:.3f}" for k, v in ratio.items()}
            print(
                f"{name}: reference (Telea, then the non-blind model) {_db(ref)} inside M; "
                f"latent shift ratio {ratios['model']}, reference {ratios['telea_vqvae']}"
            )
    out_name = shown(args.out)
    print(f"wrote {out_name}/metrics.json and {out_name}/report.md")
    return 0
