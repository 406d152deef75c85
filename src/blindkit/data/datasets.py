"""Map-style datasets over source images, resized for batching, and the natural-image collate.

Samples are resized in the DataLoader worker (``resize`` stretches, ``letterbox`` keeps the
aspect ratio and pads; masks always use nearest-neighbour sampling), so every batch stacks.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from typing import Any, Literal

import cv2
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset, default_collate

from blindkit.data.source import ImageRef, Source

__all__ = ["BackgroundDataset", "NaturalCollate", "NaturalDataset", "ResizeMode", "fit_size"]

ResizeMode = Literal["resize", "letterbox"]


def fit_size(
    x: Tensor,
    size: tuple[int, int],
    mode: ResizeMode = "letterbox",
    mask: bool = False,
    pad_value: float = 0.5,
) -> Tensor:
    """Resize a ``(C, h, w)`` image or mask to ``size`` = (H, W).

    Args:
        x: the image (area averaging when shrinking, bilinear when growing) or the mask
            (nearest neighbour).
        size: the output size.
        mode: ``resize`` stretches; ``letterbox`` scales to fit and pads centrally.
        mask: treat ``x`` as a mask (nearest-neighbour, padding 0).
        pad_value: letterbox padding of images.
    """
    h, w = int(x.shape[1]), int(x.shape[2])
    oh, ow = size
    if mode == "resize":
        nh, nw = oh, ow
    else:
        s = min(oh / h, ow / w)
        nh, nw = min(oh, max(1, round(h * s))), min(ow, max(1, round(w * s)))
    arr = x.numpy().transpose(1, 2, 0)  # OpenCV in the worker: no thread-pool round trips
    if (nh, nw) != (h, w):
        if mask:
            interp = cv2.INTER_NEAREST_EXACT
        else:
            interp = cv2.INTER_AREA if nh < h or nw < w else cv2.INTER_LINEAR
        arr = cv2.resize(np.ascontiguousarray(arr), (nw, nh), interpolation=interp)
        arr = arr.reshape(nh, nw, -1)
    out = np.full((oh, ow, x.shape[0]), 0.0 if mask else pad_value, np.float32)
    y0, x0 = (oh - nh) // 2, (ow - nw) // 2
    out[y0 : y0 + nh, x0 : x0 + nw] = np.clip(arr, 0.0, 1.0)
    return torch.from_numpy(out.transpose(2, 0, 1).copy())


class _SourceDataset(Dataset[dict[str, Any]]):
    def __init__(
        self,
        items: Sequence[tuple[Source, ImageRef]],
        size: tuple[int, int],
        mode: ResizeMode = "letterbox",
        pad_value: float = 0.5,
    ) -> None:
        self.items, self.size, self.mode, self.pad_value = list(items), size, mode, pad_value

    def __len__(self) -> int:
        return len(self.items)


class BackgroundDataset(_SourceDataset):
    """Backgrounds x_c: items ``{"image": (3, H, W), "index": int}``."""

    def __getitem__(self, index: int) -> dict[str, Any]:
        src, ref = self.items[index]
        image = fit_size(src.load_image(ref), self.size, self.mode, pad_value=self.pad_value)
        return {"image": image, "index": index}


class NaturalDataset(_SourceDataset):
    """Natural images of Z_c': items ``{"natural": (3, H, W), "natural_mask": (1, H, W)}``."""

    def __getitem__(self, index: int) -> dict[str, Any]:
        src, ref = self.items[index]
        image, mask = src.load_natural(ref)
        return {
            "natural": fit_size(image, self.size, self.mode, pad_value=self.pad_value),
            "natural_mask": fit_size(mask, self.size, self.mode, mask=True),
        }


class NaturalCollate:
    """Collate backgrounds and add ``round(ratio * B)`` natural images to each batch.

    Runs in the DataLoader worker. With ``fixed_seed`` the draw is a function of the seed and
    the batch's first index (which encodes the epoch in training, see
    :class:`~blindkit.data.seeding.EpochSampler`): validation batches are the same every epoch
    and a resumed run draws what the uninterrupted one did. Without it, the naturals come from
    torch's RNG (seeded per worker by the DataLoader).

    Args:
        naturals: the natural images (``None`` or empty: no naturals).
        ratio: naturals per background.
        fixed_seed: seed of the per-batch draw, or ``None`` for fresh draws.
    """

    def __init__(
        self, naturals: NaturalDataset | None, ratio: float, fixed_seed: int | None = None
    ) -> None:
        self.naturals, self.ratio, self.fixed_seed = naturals, ratio, fixed_seed

    def __call__(self, samples: list[dict[str, Any]]) -> dict[str, Any]:
        batch: dict[str, Any] = default_collate(samples)
        n_avail = 0 if self.naturals is None else len(self.naturals)
        n = round(self.ratio * len(samples))
        if self.naturals is None or n_avail == 0 or n == 0:
            return batch
        if self.fixed_seed is None:
            picks = torch.randint(0, n_avail, (n,)).tolist()
        else:
            rng = random.Random(self.fixed_seed * 1_000_003 + int(samples[0]["index"]))
            picks = [rng.randrange(n_avail) for _ in range(n)]
        nat = default_collate([self.naturals[i] for i in picks])
        batch["natural"], batch["natural_mask"] = nat["natural"], nat["natural_mask"]
        return batch
