"""``blindkit remove``: decode images through a blind model, without any mask."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from blindkit.cli.options import OneLineParser, device, int_in_range

#: Largest ``--size``: a 8192 px side already needs gigabytes of activations.
MAX_SIZE = 8192

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``blindkit remove``."""
    p = OneLineParser(
        prog="blindkit remove",
        description=(
            "Decode each image through the blind model with no mask (x -> D(E(x))) and write "
            "OUT/<stem>.png at the input's resolution. A directory argument means every image "
            "in it. Existing output files are refused unless --overwrite is given."
        ),
    )
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files or directories")
    p.add_argument("--ckpt", required=True, help="blind checkpoint")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--size",
        type=int_in_range(8, MAX_SIZE),
        help=(
            "process at this longer side (resized, multiples of 8) and resize back; default: "
            "the image's own resolution, edge-padded to a multiple of 8 and cropped back"
        ),
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace OUT/<stem>.png files that already exist (refused otherwise)",
    )
    p.add_argument("--device", type=device, default="cpu", help="torch device (cpu)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit remove``; returns the exit status."""
    args = build_parser().parse_args(list(argv))
    from blindkit.checkpoint import CheckpointError, load_vqvae
    from blindkit.evaluation.removal import RemovalError, check_out_dir, remove_objects

    try:
        check_out_dir(args.out)
        net = load_vqvae(args.ckpt, map_location=args.device)
        written = remove_objects(
            net,
            args.images,
            args.out,
            size=args.size,
            device=args.device,
            progress=not args.no_progress,
            overwrite=args.overwrite,
        )
    except (CheckpointError, RemovalError) as exc:
        print(f"blindkit remove: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {len(written)} image(s) to {args.out}")
    return 0
