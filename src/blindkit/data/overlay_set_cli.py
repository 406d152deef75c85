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
import copy
import sys
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from blindkit.data.class_sets import ClassSet
from blindkit.data.coco import CocoInstances
from blindkit.data.cutouts import CutoutBank, progress_bar
from blindkit.data.datamodule import BlindDataModule
from blindkit.data.datasets import fit_size
from blindkit.data.errors import DataError, EmptySplitError
from blindkit.data.overlay import OverlayOutput
from blindkit.data.overlay_set import check_overlay_set_out, write_overlay_set
from blindkit.data.source import HeldOutSplit
from blindkit.recipe import RecipeError

__all__ = ["main", "make_overlay_set"]


def _samples(
    dm: BlindDataModule, n: int, seed: int, progress: bool, chunk: int = 32
) -> tuple[list[str], Iterator[dict[str, Any]]]:
    dm.scan()
    split = dm.val_split
    backgrounds = dm.verify(split.backgrounds, False, "held-out backgrounds")
    if not backgrounds:
        raise EmptySplitError(
            f"the held-out split ({dm.held_out!r}) has no background without "
            f"{dm.class_set.name!r}; raise the held-out fraction"
        )
    if not split.objects:
        raise EmptySplitError(
            f"the held-out split ({dm.held_out!r}) has no cut-out of {dm.class_set.name!r}; "
            "raise the held-out fraction"
        )
    bank = CutoutBank.build(split.objects, dm.cutout_size, dm.bad, dm.max_cutouts, seed, progress)
    classes = sorted(set(bank.class_names))
    missing = sorted({o.class_name for _, o in dm.train_split.objects} - set(classes))
    if missing:
        warnings.warn(
            f"no held-out cut-out of {', '.join(missing)}: the set holds only "
            f"{', '.join(classes)} (raise the held-out fraction to include them)",
            stacklevel=3,
        )
    overlay = copy.deepcopy(dm.overlay)
    overlay.k_min = overlay.k_max = 1
    g = torch.Generator().manual_seed(seed)
    order = torch.randperm(len(backgrounds), generator=g).tolist()
    plan = [(i, classes[i % len(classes)], order[i % len(order)]) for i in range(n)]

    def load(item: tuple[Any, Any]) -> Tensor:
        src, ref = item
        return fit_size(src.load_image(ref), dm.size, dm.resize, pad_value=dm.pad_value)

    members = {
        c: torch.tensor([k for k, name in enumerate(bank.class_names) if name == c])
        for c in classes
    }

    def sample(j: int, i: int, cname: str, x: Tensor, out: OverlayOutput) -> dict[str, Any]:
        src, ref = backgrounds[plan[i][2]]
        objs = []
        for rec in out.params.record(j):
            k = int(members[cname][int(str(rec.pop("bank_index")))])
            objs.append({**bank.records[k], **rec})
        return {
            "image": x[j],
            "overlay": out.overlay[j],
            "overlay_mask": out.mask[j],
            "class_name": cname,
            "record": {
                "source": src.name,
                "image": ref.key,
                "image_id": ref.image_id,
                "objects": objs,
            },
        }

    def generate() -> Iterator[dict[str, Any]]:
        bar = progress_bar(n, "overlay set", progress)
        for start in range(0, n, chunk):  # in plan order, one overlay call per class and chunk
            done: dict[int, dict[str, Any]] = {}
            for cname in classes:
                part = [p for p in plan[start : start + chunk] if p[1] == cname]
                if not part:
                    continue
                x = torch.stack([load(backgrounds[b]) for _, _, b in part])
                m = members[cname]
                out = overlay(x, bank.rgb[m], bank.mask[m], generator=g)
                for j, (i, _, _) in enumerate(part):
                    done[i] = sample(j, i, cname, x, out)
            for i in sorted(done):
                yield done[i]
                if bar is not None:
                    bar.update(1)
        if bar is not None:
            bar.close()

    return classes, generate()


def make_overlay_set(
    dm: BlindDataModule,
    out: str | Path,
    n: int = 200,
    seed: int = 0,
    overwrite: bool = False,
    progress: bool = False,
) -> Path:
    """Write ``n`` held-out samples of ``dm``'s pipeline as a fixed evaluation set.

    Args:
        dm: the (not necessarily set-up) datamodule whose sources, class set, held-out split,
            image size and overlay parameters are used; the overlay pastes one object each.
        out: the folder to write.
        n: number of samples.
        seed: seed of the background order and the overlays.
        overwrite: replace an existing set.
        progress: show progress bars.

    Returns:
        The folder (read it with :class:`~blindkit.data.overlay_set.OverlaySet`).

    Raises:
        EmptySplitError: the held-out split has no backgrounds or no cut-outs.
        OverlaySetError: ``out`` holds a set and ``overwrite`` is false (checked first).
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    check_overlay_set_out(out, overwrite)
    classes, samples = _samples(dm, n, seed, progress)
    meta = {
        "classes": classes,
        "class_set": dm.class_set.name,
        "n": n,
        "held_out": {
            "fraction": dm.held_out.fraction,
            "seed": dm.held_out.seed,
            "keys_file": dm.held_out.keys_file,
        },
        "sources": [repr(s) for s in dm.sources],
        "overlay": repr(dm.overlay),
        "image_size": list(dm.size),
        "resize": dm.resize,
    }
    root = write_overlay_set(out, samples, meta, seed=seed, overwrite=overwrite)
    dm.bad.warn("blindkit data overlay-set")
    return root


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
    p.add_argument("--seed", type=int, default=0, help="seed of the set (0)")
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
        if held is not None:
            dm.held_out = held
        if args.on_bad_sample is not None:
            dm.bad.policy = args.on_bad_sample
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
        dm = _datamodule(args, parser)
        root = make_overlay_set(
            dm, args.out, args.n, args.seed, args.overwrite, progress=not args.no_progress
        )
    except (DataError, RecipeError, ValueError) as exc:
        print(f"blindkit data overlay-set: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.n} samples ({dm.class_set.name}) to {root}")
    return 0
