"""See what a recipe trains on: the grid behind ``blindkit data preview``.

Writes a grid whose rows are x_c (backgrounds after train-time augmentation), x_c' (with the
pasted objects), M, and natural images of Z_c' with their class masks tinted red (when the
recipe's sources have natural images).
"""

from __future__ import annotations

import torch
from torch import Tensor
from torch.utils.data import default_collate

from blindkit.data.datamodule import BlindDataModule
from blindkit.data.errors import DataError
from blindkit.images import make_grid

__all__ = ["preview_grid"]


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
