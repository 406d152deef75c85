"""``blindkit data preview --config RECIPE --out grid.png``: see what a recipe trains on.

The grid is :func:`blindkit.data.preview.preview_grid`. An existing ``--out`` is refused
before any work unless ``--overwrite`` is given; the file is written atomically
(:func:`blindkit.files.write_bytes`), so a full disk leaves the old one as it was.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from blindkit.cli.messages import report, report_write
from blindkit.cli.options import OneLineParser, add_overwrite, int_in_range, output_file, seed_type
from blindkit.data.datamodule import BlindDataModule
from blindkit.data.errors import DataError
from blindkit.data.preview import preview_grid
from blindkit.data.recipe_data import datamodule_from_recipes
from blindkit.errors import BlindkitError
from blindkit.files import check_new, shown
from blindkit.images import write_png
from blindkit.outputs import clean_stale
from blindkit.recipe import RecipeError

__all__ = ["main"]


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit data preview``; returns the exit status."""
    p = OneLineParser(
        prog="blindkit data preview",
        description="Write a grid of (x_c, x_c', M, natural) from a recipe's data pipeline.",
    )
    p.add_argument("--config", action="append", required=True, help="recipe(s), merged in order")
    p.add_argument("--out", required=True, type=output_file, help="PNG file to write")
    p.add_argument("--n", type=int_in_range(1, 1024), default=8, help="columns (8)")
    p.add_argument("--seed", type=seed_type, default=0, help="seed (0)")
    p.add_argument("--split", choices=["train", "val"], default="train")
    p.add_argument(
        "--verify",
        action="store_true",
        help="decode every image of the recipe's data first (verify_images: true), so a broken "
        "image anywhere is reported, not only in the columns drawn",
    )
    add_overwrite(p, "an existing --out file")
    args = p.parse_args(list(argv))
    try:
        check_new(args.out, args.overwrite)  # before any work
        clean_stale("blindkit data preview", args.out)  # a killed run's temporary file
        dm = datamodule_from_recipes(args.config, {"verify_images": True} if args.verify else None)
        if not isinstance(dm, BlindDataModule):
            p.error(f"the recipe's data is {type(dm).__name__}; preview needs a BlindDataModule")
        grid = preview_grid(dm, args.n, args.seed, train=args.split == "train")
        path = write_png(Path(args.out), grid, overwrite=args.overwrite)
    except (DataError, RecipeError, ValueError, BlindkitError) as exc:
        return report("blindkit data preview", exc)
    except OSError as exc:  # an OS refusal no layer below named: the file and the reason
        return report_write("blindkit data preview", exc, args.out)
    print(dm.describe())
    nat = ", natural" if dm.train_naturals is not None else ""
    print(f"wrote {shown(path)} (rows: x_c, x_c', M{nat})")
    if not args.verify:
        print(
            "note: only the images drawn were read; --verify decodes them all (images are "
            "checked when first read in training)",
            file=sys.stderr,
        )
    return 0
