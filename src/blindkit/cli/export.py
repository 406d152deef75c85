"""``blindkit export``: the blind encoder (x -> e) or the whole autoencoder (ONNX, pt2, TorchScript)."""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path

from blindkit.cli.messages import report
from blindkit.cli.options import add_overwrite, command_parser, int_in_range
from blindkit.files import not_writable, shown

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``blindkit export``."""
    from blindkit.evaluation.export import EXPORT_FORMATS, ONNX_OPSET, ONNX_OPSETS

    p = command_parser(
        "export",
        "Export a checkpoint's network in eval mode (codebooks frozen): the encoder "
        "(image -> latent e) or the full autoencoder (image -> reconstruction). Input "
        "'image' is (B, C, H, W) float32 in [0, 1], C the checkpoint's in_channels (3 for "
        "RGB), H and W multiples of 8; batch, H and W are dynamic. onnx and pt2 go through "
        "torch.export; torchscript is deprecated by torch 2.13 and kept for existing users. "
        "The file is written whole or not at all; an existing --out is refused unless "
        "--overwrite is given.",
    )
    p.add_argument("--ckpt", required=True, help="checkpoint to export")
    p.add_argument("--format", choices=EXPORT_FORMATS, required=True)
    p.add_argument("--part", choices=("encoder", "full"), default="encoder", help="(encoder)")
    p.add_argument("--out", required=True, help="output file (.onnx, .pt2 or .pt)")
    p.add_argument(
        "--opset",
        type=int_in_range(*ONNX_OPSETS),
        default=ONNX_OPSET,
        help=f"ONNX opset, {ONNX_OPSETS[0]} to {ONNX_OPSETS[1]} ({ONNX_OPSET})",
    )
    p.add_argument(
        "--example-size",
        type=int_in_range(8, 4096),
        default=64,
        help="side of the tracing input, a multiple of 8 (64)",
    )
    add_overwrite(p, "--out if it exists")
    return p


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and a.samefile(b))
    except OSError:
        return False


def _out_problem(out: Path, ckpt: Path, overwrite: bool = False) -> str | None:
    """Why ``--out`` cannot be written, checked before any work (``None``: it can)."""
    name = shown(out)
    if _same_file(out, ckpt):
        return f"--out {name} is the checkpoint itself; choose another file"
    if out.is_dir():
        return f"--out {name} is a folder; give a file name"
    if (out.exists() or out.is_symlink()) and not overwrite:
        return f"--out {name} already exists; pass --overwrite to replace it"
    for parent in out.parents:
        if not parent.exists():
            continue
        if not parent.is_dir():
            return f"--out {name}: cannot write: not a directory ({shown(parent)} is a file)"
        if not os.access(parent, os.W_OK | os.X_OK):
            return f"--out {name}: cannot write: {not_writable(parent)} ({shown(parent)})"
        return None
    return None


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit export``; returns the exit status."""
    args = build_parser().parse_args(list(argv))
    problem = _out_problem(Path(args.out), Path(args.ckpt), args.overwrite)
    if problem is not None:
        return report("blindkit export", problem)
    from blindkit.checkpoint import load_vqvae
    from blindkit.errors import BlindkitError
    from blindkit.evaluation.export import export_model

    try:
        net = load_vqvae(args.ckpt)
        out = export_model(
            net,
            args.out,
            format=args.format,
            part=args.part,
            example_size=args.example_size,
            opset=args.opset,
            overwrite=args.overwrite,
        )
    except BlindkitError as exc:  # checkpoint, exporter, the file: one line
        return report("blindkit export", exc)
    print(f"wrote {args.part} as {args.format} to {shown(out)}")
    return 0
