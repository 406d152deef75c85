"""``blindkit data preview --config RECIPE --out grid.png``: see what a recipe trains on.

Writes a grid whose rows are x_c (backgrounds after train-time augmentation), x_c' (with the
pasted objects), M, and natural images of Z_c' with their class masks tinted red (when the
recipe's sources have natural images).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import torch
from torch import Tensor
from torch.utils.data import default_collate

from blindkit.cli.options import OneLineParser, int_in_range, output_file
from blindkit.data.datamodule import BlindDataModule
from blindkit.data.errors import DataError
from blindkit.images import make_grid, write_png
from blindkit.recipe import RecipeError

__all__ = ["main", "preview_grid"]


def _tint(image: Tensor, mask: Tensor) -> Tensor:
    red = torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1)
    return image * (1 - 0.5 * mask) + red * 0.5 * mask


def preview_grid(dm: BlindDataModule, n: int = 8, seed: int = 0, train: bool = True) -> Tensor:
    """A ``(3, H', W')`` grid of ``n`` columns: x_c, x_c', M and (if any) tinted naturals.

    Args:
        dm: the datamodule (set up here if needed).
        n: columns (backgrounds).
        seed: seed of the sample choice, the augmentation and the overlays.
        train: use the training pipeline (augmentation, training cut-outs); else validation.
    """
    dm.setup("fit")
    torch.manual_seed(seed)
    ds = dm.train_set if train else dm.val_set
    if len(ds) == 0:
        raise DataError("the chosen split has no backgrounds to preview")
    picks = torch.randperm(len(ds))[:n].tolist()
    batch = default_collate([ds[i] for i in picks])
    naturals = dm.train_naturals if train else dm.val_naturals
    if naturals is not None and len(naturals):
        nat = default_collate([naturals[i] for i in torch.randint(0, len(naturals), (n,)).tolist()])
        batch["natural"], batch["natural_mask"] = nat["natural"], nat["natural_mask"]
    out, _ = dm.compose(batch, train, generator=torch.Generator().manual_seed(seed))
    rows = [out["image"], out["overlay"], out["overlay_mask"].expand(-1, 3, -1, -1)]
    if "natural" in out:
        rows.append(_tint(out["natural"], out["natural_mask"]))
    return make_grid(torch.cat([r.float().cpu().clamp(0, 1) for r in rows]), len(picks))


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit data preview``; returns the exit status."""
    p = OneLineParser(
        prog="blindkit data preview",
        description="Write a grid of (x_c, x_c', M, natural) from a recipe's data pipeline.",
    )
    p.add_argument("--config", action="append", required=True, help="recipe(s), merged in order")
    p.add_argument("--out", required=True, type=output_file, help="PNG file to write")
    p.add_argument("--n", type=int_in_range(1, 1024), default=8, help="columns (8)")
    p.add_argument("--seed", type=int, default=0, help="seed (0)")
    p.add_argument("--split", choices=["train", "val"], default="train")
    p.add_argument(
        "--verify",
        action="store_true",
        help="decode every image of the recipe's data first (verify_images: true), so a broken "
        "image anywhere is reported, not only in the columns drawn",
    )
    args = p.parse_args(list(argv))
    from blindkit.data.recipe_data import datamodule_from_recipes

    try:
        dm = datamodule_from_recipes(args.config, {"verify_images": True} if args.verify else None)
        if not isinstance(dm, BlindDataModule):
            p.error(f"the recipe's data is {type(dm).__name__}; preview needs a BlindDataModule")
        grid = preview_grid(dm, args.n, args.seed, train=args.split == "train")
        path = write_png(Path(args.out), grid)
    except (DataError, RecipeError, ValueError) as exc:
        print(f"blindkit data preview: error: {exc}", file=sys.stderr)
        return 2
    print(dm.describe())
    nat = ", natural" if dm.train_naturals is not None else ""
    print(f"wrote {path} (rows: x_c, x_c', M{nat})")
    if not args.verify:
        print(
            "note: only the images drawn were read; --verify decodes them all (images are "
            "checked when first read in training)",
            file=sys.stderr,
        )
    return 0
