"""Generated Siamese pairs: coloured shapes ("the class") pasted on smooth backgrounds.

Used by the tests, the benchmarks and the quickstart on a fresh machine: no download, seeded,
and cheap at 32-128 px. Each sample is a function of ``(seed, index, epoch)``, so every epoch
draws fresh overlays (§III-B) while a run stays reproducible.
"""

from __future__ import annotations

import math

import lightning.pytorch as pl
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset

from blindkit.batch import BlindBatch
from blindkit.registry import register

__all__ = ["SyntheticShapes", "SyntheticShapesDataModule", "random_shapes", "smooth_background"]


def smooth_background(n: int, size: int, generator: torch.Generator) -> Tensor:
    """``(n, 3, size, size)`` smooth backgrounds: colour gradients plus low-frequency waves."""
    yy, xx = torch.meshgrid(torch.linspace(0, 1, size), torch.linspace(0, 1, size), indexing="ij")
    base = torch.rand(n, 3, 1, 1, generator=generator) * 0.6 + 0.2
    gx = (torch.rand(n, 3, 1, 1, generator=generator) - 0.5) * 0.5
    gy = (torch.rand(n, 3, 1, 1, generator=generator) - 0.5) * 0.5
    freq = torch.rand(n, 1, 1, 1, generator=generator) * 4 + 1
    phase = torch.rand(n, 1, 1, 1, generator=generator) * 2 * math.pi
    wave = 0.08 * torch.sin(2 * math.pi * freq * (xx + 0.5 * yy) + phase)
    return (base + gx * xx + gy * yy + wave).clamp(0, 1)


def random_shapes(
    n: int, size: int, generator: torch.Generator, max_objects: int = 2
) -> tuple[Tensor, Tensor]:
    """Saturated ellipses and rectangles with stripes: ``(n, 3, s, s)`` colour, ``(n, 1, s, s)`` mask."""
    yy, xx = torch.meshgrid(torch.arange(size).float(), torch.arange(size).float(), indexing="ij")
    mask = torch.zeros(n, 1, size, size)
    colour = torch.zeros(n, 3, size, size)
    k = torch.randint(1, max_objects + 1, (n,), generator=generator)
    for j in range(max_objects):
        cx = torch.rand(n, 1, 1, generator=generator) * size * 0.6 + size * 0.2
        cy = torch.rand(n, 1, 1, generator=generator) * size * 0.6 + size * 0.2
        rx = torch.rand(n, 1, 1, generator=generator) * size * 0.15 + size * 0.08
        ry = torch.rand(n, 1, 1, generator=generator) * size * 0.15 + size * 0.08
        is_rect = torch.rand(n, 1, 1, generator=generator) < 0.5
        ell = ((xx - cx) / rx) ** 2 + ((yy - cy) / ry) ** 2 <= 1
        rect = ((xx - cx).abs() <= rx) & ((yy - cy).abs() <= ry)
        m = torch.where(is_rect, rect, ell) & (j < k).view(n, 1, 1)
        hue = torch.rand(n, 3, 1, 1, generator=generator)
        hue = (hue - hue.mean(1, keepdim=True)) * 2.5 + 0.5  # saturated, unlike backgrounds
        stripes = 0.15 * torch.sin(xx / 2.0).expand(n, 1, size, size)
        col = (hue + stripes).clamp(0, 1)
        m4 = m.unsqueeze(1).float()
        colour = colour * (1 - m4) + col * m4
        mask = torch.maximum(mask, m4)
    return colour, mask


class SyntheticShapes(Dataset[BlindBatch]):
    """``length`` Siamese samples drawn afresh for each epoch.

    Args:
        length: samples per epoch.
        size: image side in pixels.
        seed: base seed.
        natural: also return a natural image with the class (and its mask) per sample.
    """

    def __init__(self, length: int = 256, size: int = 64, seed: int = 0, natural: bool = False):
        self.length, self.size, self.seed, self.natural = length, size, seed, natural
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Draw new overlays: sample ``i`` of epoch ``e`` is a function of (seed, i, e)."""
        self.epoch = epoch

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> BlindBatch:
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch * 7919 + index)
        bg = smooth_background(2 if self.natural else 1, self.size, g)
        col, mask = random_shapes(2 if self.natural else 1, self.size, g)
        x_c = bg[0]
        out: BlindBatch = {
            "image": x_c,
            "overlay": x_c * (1 - mask[0]) + col[0] * mask[0],
            "overlay_mask": mask[0],
        }
        if self.natural:
            out["natural"] = bg[1] * (1 - mask[1]) + col[1] * mask[1]
            out["natural_mask"] = mask[1]
        return out


@register("datamodule", "synthetic-shapes")
class SyntheticShapesDataModule(pl.LightningDataModule):
    """Generated shape pairs, the default data of tests and the offline quickstart.

    Args:
        size: image side (divisible by 8).
        train_length: training samples per epoch.
        val_length: validation samples (fixed: the same every epoch).
        batch_size: batch size.
        natural: add natural images with the class to each batch.
        num_workers: DataLoader workers.
        seed: base seed; validation uses ``seed + 1``.
    """

    def __init__(
        self,
        size: int = 64,
        train_length: int = 512,
        val_length: int = 64,
        batch_size: int = 16,
        natural: bool = False,
        num_workers: int = 0,
        seed: int = 0,
    ) -> None:
        super().__init__()
        if size % 8:
            raise ValueError(f"size must be divisible by 8, got {size}")
        self.size, self.batch_size, self.num_workers = size, batch_size, num_workers
        self.train_set = SyntheticShapes(train_length, size, seed, natural)
        self.val_set = SyntheticShapes(val_length, size, seed + 1, natural)

    def _loader(self, ds: SyntheticShapes, shuffle: bool) -> DataLoader[BlindBatch]:
        return DataLoader(
            ds,
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader[BlindBatch]:
        if self.trainer is not None:
            self.train_set.set_epoch(self.trainer.current_epoch)
        return self._loader(self.train_set, shuffle=True)

    def val_dataloader(self) -> DataLoader[BlindBatch]:
        return self._loader(self.val_set, shuffle=False)

    def test_dataloader(self) -> DataLoader[BlindBatch]:
        return self._loader(self.val_set, shuffle=False)

    def predict_dataloader(self) -> DataLoader[BlindBatch]:
        return self._loader(self.val_set, shuffle=False)
