r"""``blindkit data overlay-set``: write a fixed evaluation overlay set from the held-out split.

Either from a COCO file::

    blindkit data overlay-set --annotations ANN.json --images DIR --classes person \\
        --n 200 --seed 0 --out DIR

or from a recipe's data section (its sources, class set, image size, overlay and held-out
split)::

    blindkit data overlay-set --config data/coco_person --n 200 --seed 0 --out DIR

Only held-out images (backgrounds and cut-outs) enter the set, and each sample holds exactly one
pasted object, so per-class figures are well defined. Classes alternate over the samples.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from blindkit.cli.messages import report, report_write
from blindkit.cli.options import seed_type
from blindkit.data.class_sets import ClassSet
from blindkit.data.coco import CocoInstances
from blindkit.data.datamodule import BlindDataModule
from blindkit.data.errors import DataError
from blindkit.data.overlay_set import check_overlay_set_out
from blindkit.data.overlay_set_make import make_overlay_set
from blindkit.data.source import HeldOutSplit
from blindkit.errors import BlindkitError
from blindkit.files import shown
from blindkit.outputs import clean_stale
from blindkit.recipe import RecipeError

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="blindkit data overlay-set",
        description="Write a fixed evaluation overlay set (x_c, x_c', M PNGs + manifest.json) "
        "from the held-out split.",
    )
    p.add_argument("--config", action="append", default=[], help="recipe(s) with a data section")
    p.add_argument("--annotations", help="COCO instances JSON")
    p.add_argument("--images", help="image folder of the COCO file")
    p.add_argument("--classes", nargs="+", help="class names (e.g. person car)")
    p.add_argument("--n", type=int, default=200, help="number of samples (200)")
    p.add_argument("--seed", type=seed_type, default=0, help="seed of the set (0)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--size", type=int, default=128, help="image side without --config (128)")
    p.add_argument("--held-out-fraction", type=float, default=None, help="held-out share (0.1)")
    p.add_argument("--held-out-seed", type=int, default=None, help="held-out hash salt (0)")
    p.add_argument("--held-out-keys", default=None, help="file listing the held-out images")
    p.add_argument("--min-area", type=float, default=256.0, help="smallest cut-out area (256)")
    p.add_argument("--min-visibility", type=float, default=0.5, help="least visible share (0.5)")
    p.add_argument("--on-bad-sample", choices=["raise", "skip"], default=None)
    p.add_argument("--overwrite", action="store_true", help="replace an existing set")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def _datamodule(args: argparse.Namespace, parser: argparse.ArgumentParser) -> BlindDataModule:
    held = None
    if any(v is not None for v in (args.held_out_fraction, args.held_out_seed, args.held_out_keys)):
        held = HeldOutSplit(
            0.1 if args.held_out_fraction is None else args.held_out_fraction,
            0 if args.held_out_seed is None else args.held_out_seed,
            args.held_out_keys,
        )
    if args.config:
        from blindkit.data.recipe_data import datamodule_from_recipes

        dm = datamodule_from_recipes(args.config)
        if not isinstance(dm, BlindDataModule):
            parser.error(f"the recipe's data is {type(dm).__name__}, not a BlindDataModule")
        overrides: dict[str, Any] = {}
        if held is not None:  # built above: its errors are the option's, not the recipe's
            overrides["held_out"] = {
                "class_path": "blindkit.data.source.HeldOutSplit",
                "init_args": {
                    "fraction": held.fraction,
                    "seed": held.seed,
                    "keys_file": held.keys_file,
                },
            }
        if args.on_bad_sample is not None:
            overrides["on_bad_sample"] = args.on_bad_sample
        if overrides:  # built again with the options as constructor arguments
            dm = datamodule_from_recipes(args.config, overrides)
            assert isinstance(dm, BlindDataModule)
        return dm
    if not (args.annotations and args.images and args.classes):
        parser.error("give --config RECIPE, or --annotations, --images and --classes")
    return BlindDataModule(
        sources=[CocoInstances(args.annotations, args.images, args.min_area, args.min_visibility)],
        class_set=ClassSet(names=args.classes),
        image_size=args.size,
        held_out=held,
        on_bad_sample=args.on_bad_sample or "raise",
    )


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit data overlay-set``; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(list(argv))
    try:
        check_overlay_set_out(args.out, args.overwrite)  # before reading any data
        clean_stale("blindkit data overlay-set", args.out)  # what a killed run left beside it
        dm = _datamodule(args, parser)
        root = make_overlay_set(
            dm, args.out, args.n, args.seed, args.overwrite, progress=not args.no_progress
        )
    except (DataError, RecipeError, ValueError, BlindkitError) as exc:
        return report("blindkit data overlay-set", exc)
    except OSError as exc:  # an OS refusal no layer below named: the file and the reason
        return report_write("blindkit data overlay-set", exc, args.out)
    print(f"wrote {args.n} samples ({dm.class_set.name}) to {shown(root)}")
    return 0
