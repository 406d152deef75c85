"""Generated Siamese pairs: coloured shapes ("the class") pasted on smooth backgrounds.

Used by the tests, the benchmarks and the quickstart on a fresh machine: no download, seeded,
and cheap at 32-128 px. Each sample is a function of ``(seed, index, epoch)``, so every epoch
draws fresh overlays (§III-B) while a run stays reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import lightning.pytorch as pl
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset, Sampler

from blindkit.batch import BlindBatch
from blindkit.registry import register

__all__ = [
    "EpochSampler",
    "SyntheticShapes",
    "SyntheticShapesDataModule",
    "random_shapes",
    "smooth_background",
]


#: Saturated object colours: red, green, blue, yellow, magenta, cyan.
PALETTE = torch.tensor(
    [
        [0.9, 0.1, 0.1],
        [0.1, 0.8, 0.1],
        [0.1, 0.2, 0.9],
        [0.95, 0.9, 0.1],
        [0.9, 0.1, 0.9],
        [0.1, 0.9, 0.9],
    ]
)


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
    """Saturated ellipses and rectangles: ``(n, 3, s, s)`` colour and ``(n, 1, s, s)`` mask.

    Colours come from :data:`PALETTE` (saturated, unlike the backgrounds), so "the class" is
    well defined and a non-blind model can learn to reconstruct it.
    """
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
        pick = torch.randint(0, len(PALETTE), (n,), generator=generator)
        jitter = 0.05 * (torch.rand(n, 3, 1, 1, generator=generator) - 0.5)
        col = (PALETTE[pick].view(n, 3, 1, 1) + jitter).clamp(0, 1).expand(n, 3, size, size)
        m4 = m.unsqueeze(1).float()
        colour = colour * (1 - m4) + col * m4
        mask = torch.maximum(mask, m4)
    return colour, mask


class EpochSampler(Sampler[int]):
    """Indices ``epoch * length + i`` in an order seeded by ``(seed, epoch)``.

    The dataset splits the index back into epoch and item, so every epoch draws new overlays,
    and a resumed run sees exactly the order an uninterrupted one would, whatever the global
    RNG did meanwhile.

    Args:
        length: items per epoch.
        seed: base seed of the order.
        shuffle: shuffle within each epoch.
        epoch_source: where to read the epoch at each ``iter`` (the trainer's
            ``current_epoch``); without one, the last :meth:`set_epoch` value is used.
            Lightning's own ``set_epoch`` argument is off by one after a resume on an epoch
            boundary, so the datamodule passes the trainer's epoch instead.
    """

    def __init__(
        self,
        length: int,
        seed: int = 0,
        shuffle: bool = True,
        epoch_source: Callable[[], int] | None = None,
    ) -> None:
        self.length, self.seed, self.shuffle = length, seed, shuffle
        self.epoch_source = epoch_source
        self.epoch = 0
        self.skip = 0  # indices to skip once, when resuming mid-epoch

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch whose order and samples to yield (without ``epoch_source``)."""
        self.epoch = epoch

    def __len__(self) -> int:
        return self.length

    def __iter__(self) -> Iterator[int]:
        if self.epoch_source is not None:
            self.epoch = self.epoch_source()
        if self.shuffle:
            g = torch.Generator().manual_seed(self.seed * 7_919 + self.epoch)
            order = torch.randperm(self.length, generator=g)
        else:
            order = torch.arange(self.length)
        skip, self.skip = self.skip, 0
        yield from (self.epoch * self.length + order[skip:]).tolist()


class SyntheticShapes(Dataset[BlindBatch]):
    """``length`` Siamese samples drawn afresh for each epoch.

    Index ``i`` in ``[0, length)`` is item ``i`` of :attr:`epoch`; larger indices (from
    :class:`EpochSampler`) encode the epoch as ``i // length``.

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
        epoch, index = divmod(index, self.length) if index >= self.length else (self.epoch, index)
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch * 7919 + index)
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
        shuffle: shuffle the training set.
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
        shuffle: bool = True,
    ) -> None:
        super().__init__()
        if size % 8:
            raise ValueError(f"size must be divisible by 8, got {size}")
        self.size, self.batch_size, self.num_workers = size, batch_size, num_workers
        self.shuffle = shuffle
        self._resume: dict[str, int] | None = None
        self.train_set = SyntheticShapes(train_length, size, seed, natural)
        self.val_set = SyntheticShapes(val_length, size, seed + 1, natural)

    def _epoch(self) -> int:
        return self.trainer.current_epoch if self.trainer is not None else 0

    def _loader(self, ds: SyntheticShapes, shuffle: bool) -> DataLoader[BlindBatch]:
        return DataLoader(
            ds,
            batch_size=self.batch_size,
            sampler=EpochSampler(len(ds), ds.seed, shuffle, self._epoch),
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            generator=torch.Generator().manual_seed(ds.seed),
        )

    def train_dataloader(self) -> DataLoader[BlindBatch]:
        loader = self._loader(self.train_set, shuffle=self.shuffle)
        if self._resume is not None:
            world = self.trainer.world_size if self.trainer is not None else 1
            skip = self._resume["batches"] * self.batch_size * world
            loader.sampler.skip = skip  # type: ignore[attr-defined]
            self._resume = None
        return loader

    def state_dict(self) -> dict[str, int]:
        """Where the training epoch stands, so a resumed run skips the batches already seen."""
        if self.trainer is None:
            return {}
        progress = self.trainer.fit_loop.epoch_loop.batch_progress.current
        return {"epoch": self.trainer.current_epoch, "batches": progress.completed}

    def load_state_dict(self, state_dict: dict[str, int]) -> None:
        """Restore the position saved by :meth:`state_dict`."""
        self._resume = dict(state_dict) if state_dict else None

    def val_dataloader(self) -> DataLoader[BlindBatch]:
        return self._loader(self.val_set, shuffle=False)

    def test_dataloader(self) -> DataLoader[BlindBatch]:
        return self._loader(self.val_set, shuffle=False)

    def predict_dataloader(self) -> DataLoader[BlindBatch]:
        return self._loader(self.val_set, shuffle=False)
