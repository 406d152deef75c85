"""Generated data: coloured shapes ("the class") and smooth backgrounds, as a :class:`Source`.

:class:`ShapesSource` (``overlay_source`` ``shapes``) makes backgrounds Z_c, natural images
Z_c' with their class masks, and shape cut-outs, each a function of ``(seed, key)``: no file,
no download, cheap at 32-128 px. ``synthetic-shapes`` (:class:`SyntheticShapesDataModule`) is
:class:`~blindkit.data.BlindDataModule` with that source, the one pair pipeline of real data:
the tests, the benchmarks and ``recipes/experiments/tiny_blind.yaml`` run the production path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import torch
from torch import Tensor

from blindkit.batch import BlindBatch
from blindkit.data.class_sets import ClassSet
from blindkit.data.datamodule import BlindDataModule
from blindkit.data.errors import DataError
from blindkit.data.overlay import Overlay
from blindkit.data.seeding import sample_seed
from blindkit.data.source import (
    BadSampleLog,
    HeldOutSplit,
    ImageRef,
    ObjectRef,
    Source,
    SourceIndex,
    crop_to_mask,
)
from blindkit.registry import register

__all__ = [
    "ShapesSource",
    "SyntheticShapesDataModule",
    "random_shapes",
    "shape_cutout",
    "shape_pairs",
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


def shape_cutout(size: int, generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """One saturated ellipse or rectangle filling a ``size`` canvas: colour and mask.

    Its longer side spans the canvas, the shorter 35-100 % of it (wide or tall); the colour is
    a :data:`PALETTE` entry with a little jitter, as :func:`random_shapes` draws them.
    """
    g = generator
    aspect = float(torch.rand((), generator=g)) * 0.65 + 0.35
    tall, is_rect = bool(torch.rand((), generator=g) < 0.5), bool(torch.rand((), generator=g) < 0.5)
    pick = int(torch.randint(0, len(PALETTE), (), generator=g))
    jitter = 0.05 * (torch.rand(3, generator=g) - 0.5)
    c, r = (size - 1) / 2, size / 2
    rx, ry = (r * aspect, r) if tall else (r, r * aspect)
    yy, xx = torch.meshgrid(torch.arange(size).float(), torch.arange(size).float(), indexing="ij")
    dx, dy = (xx - c) / rx, (yy - c) / ry
    inside = (dx.abs() <= 1) & (dy.abs() <= 1) if is_rect else dx**2 + dy**2 <= 1
    mask = inside.float().unsqueeze(0)
    colour = (PALETTE[pick] + jitter).clamp(0, 1).view(3, 1, 1) * mask
    return colour, mask


class _HeldOutKeys(HeldOutSplit):
    """The held-out split of :class:`ShapesSource`: the keys of its ``val`` part."""

    def __init__(self, name: str) -> None:
        super().__init__(fraction=0.0)
        self.prefix = f"{name}/val/"

    def __repr__(self) -> str:
        return f"_HeldOutKeys(prefix={self.prefix!r})"

    def __call__(self, key: str) -> bool:
        return key.startswith(self.prefix)


@register("overlay_source", "shapes")
class ShapesSource(Source):
    """Generated backgrounds, natural images and shape cut-outs (no files).

    Every item is a function of ``(seed, key)``. Keys are ``{name}/{train|val}/{kind}/{i}``, so
    a held-out split that holds out the ``val`` keys (:meth:`held_out`) gives the two splits
    exact sizes and disjoint backgrounds and shapes.

    Args:
        backgrounds: training backgrounds Z_c (smooth colour gradients and waves).
        held_out_backgrounds: held-out backgrounds.
        objects: training shape cut-outs.
        held_out_objects: held-out shape cut-outs.
        natural: also make one natural image (a background with 1-2 shapes, and their mask)
            per background.
        size: side of the images and of the cut-out canvases.
        class_name: the shapes' class; the datamodule's class set must name it.
        seed: seed of the whole set.
        name: label for messages and keys.
    """

    def __init__(
        self,
        backgrounds: int = 512,
        held_out_backgrounds: int = 64,
        objects: int = 256,
        held_out_objects: int = 64,
        natural: bool = False,
        size: int = 64,
        class_name: str = "shape",
        seed: int = 0,
        name: str = "shapes",
    ) -> None:
        super().__init__(name)
        counts = (backgrounds, held_out_backgrounds, objects, held_out_objects)
        if min(counts) < 0 or objects < 1 or size < 8:
            raise ValueError(f"need counts >= 0, objects >= 1 and size >= 8, got {counts}, {size}")
        self.counts = {
            "train": (backgrounds, objects),
            "val": (held_out_backgrounds, held_out_objects),
        }
        self.natural, self.size = natural, size
        self.class_name, self.seed = class_name, seed

    def held_out(self) -> HeldOutSplit:
        """The split that holds out exactly this source's ``val`` items."""
        return _HeldOutKeys(self.name)

    def list_categories(self) -> list[str]:
        """The one class this source makes (``class_name``)."""
        return [self.class_name]

    def _ref(self, split: str, kind: str, i: int) -> ImageRef:
        key = f"{self.name}/{split}/{kind}/{i:06d}"
        return ImageRef(key, f"{self.name}:{key}", key, (self.size, self.size))

    def scan(self, class_set: ClassSet | None, bad: BadSampleLog) -> SourceIndex:
        if class_set is None:
            raise DataError(f"{self.name}: ShapesSource needs a class set")
        class_set.resolve({0: self.class_name}, source=self.name, strict=False)
        index = SourceIndex(classes=[self.class_name], categories=[self.class_name])
        for split, (n_bg, n_obj) in self.counts.items():
            index.backgrounds += [self._ref(split, "background", i) for i in range(n_bg)]
            if self.natural:
                index.naturals += [self._ref(split, "natural", i) for i in range(n_bg)]
            for i in range(n_obj):
                index.objects.append(
                    ObjectRef(self._ref(split, "object", i), str(i), self.class_name)
                )
        return index

    def _generator(self, ref: ImageRef) -> torch.Generator:
        return torch.Generator().manual_seed(sample_seed(self.seed, ref.key))

    def load_natural(self, ref: ImageRef) -> tuple[Tensor, Tensor]:
        g = self._generator(ref)
        bg = smooth_background(1, self.size, g)[0]
        colour, mask = random_shapes(1, self.size, g)
        return bg * (1 - mask[0]) + colour[0] * mask[0], mask[0]

    def load_image(self, ref: ImageRef) -> Tensor:
        if "/natural/" in ref.key:
            return self.load_natural(ref)[0]
        if "/object/" in ref.key:
            return shape_cutout(self.size, self._generator(ref))[0]
        return smooth_background(1, self.size, self._generator(ref))[0]

    def load_class_mask(self, ref: ImageRef, size: tuple[int, int]) -> Tensor:
        if "/natural/" not in ref.key:
            return torch.zeros(1, *size)
        return self.load_natural(ref)[1]

    def load_objects(
        self, ref: ImageRef, objects: Sequence[ObjectRef]
    ) -> list[tuple[Tensor, Tensor]]:
        rgb, mask = shape_cutout(self.size, self._generator(ref))
        return [crop_to_mask(rgb, mask, f"{self.name}: shape {ref.key}")] * len(objects)


@register("datamodule", "synthetic-shapes")
class SyntheticShapesDataModule(BlindDataModule):
    """:class:`~blindkit.data.BlindDataModule` on generated shapes: the tests' and quickstart's data.

    A preset, not a second pipeline: a :class:`ShapesSource`, a class set naming its class, an
    :class:`~blindkit.data.Overlay` that pastes 1-2 shapes of 16-46 % of the image side into
    its central 60 %, no augmentation, and a held-out split of exactly ``val_length``.

    Args:
        size: image side (divisible by 8).
        train_length: training backgrounds (samples per epoch).
        val_length: held-out backgrounds (the same pairs every epoch).
        batch_size: batch size.
        natural: add as many natural images (shapes in the scene, with their mask) as
            backgrounds to each batch.
        num_workers: DataLoader workers.
        seed: seed of the generated images and of every draw.
        shuffle: shuffle the training set.
        objects: shape cut-outs in the training bank (a quarter as many held out).
        mask_mode: ``binary`` or ``soft`` M (see :class:`~blindkit.data.BlindDataModule`).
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
        objects: int = 256,
        mask_mode: Literal["binary", "soft"] = "binary",
    ) -> None:
        if size % 8:
            raise ValueError(f"size must be divisible by 8, got {size}")
        source = ShapesSource(
            train_length, val_length, objects, max(1, objects // 4), natural, size, seed=seed
        )
        super().__init__(
            [source],
            ClassSet(names=[source.class_name], name="shapes"),
            overlay=Overlay(k_min=1, k_max=2, scale=(0.16, 0.46), rotation=0.0, translate=0.6),
            image_size=size,
            resize="resize",
            cutout_size=size,
            max_cutouts=None,
            batch_size=batch_size,
            shuffle=shuffle,
            num_workers=num_workers,
            persistent_workers=num_workers > 0,
            natural_ratio=1.0 if natural else 0.0,
            held_out=source.held_out(),
            augment=False,
            mask_mode=mask_mode,
            val_size=None,
            seed=seed,
        )


def shape_pairs(n: int, size: int = 32, seed: int = 0, natural: bool = False) -> BlindBatch:
    """``n`` held-out Siamese pairs of :class:`SyntheticShapesDataModule`, as one batch.

    The pairs validation sees (the production path: the loader, then
    :meth:`~blindkit.data.BlindDataModule.compose`), for tests and examples that need a batch.
    """
    dm = SyntheticShapesDataModule(size, 1, n, n, natural, seed=seed)
    dm.setup("validate")
    return dm.compose(next(iter(dm.val_dataloader())), train=False)[0]
