"""The cut-out bank: objects of Z_c' on square canvases, ready for :class:`~blindkit.data.Overlay`.

Each object is cropped to its mask box, scaled so that its longer side fills the canvas, and
centred; colours outside the mask are zeroed. The bank is kept as ``uint8`` (a quarter of the
memory of floats) and moved to the device once; the overlay converts only the objects it draws.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import torch
from torch import Tensor

from blindkit.data.errors import DataError, EmptySplitError
from blindkit.data.source import BadSampleLog, ObjectRef, Source

__all__ = ["CutoutBank", "LazyBanks", "fit_canvas", "progress_bar"]


def fit_canvas(rgb: Tensor, mask: Tensor, size: int) -> tuple[Tensor, Tensor]:
    """Scale a tight ``(3, h, w)`` / ``(1, h, w)`` crop so its longer side is ``size``; centre it.

    Colour is resized premultiplied by alpha (area averaging when shrinking), so object edges
    carry no background colour.

    Returns:
        ``(3, size, size)`` colours (zero outside the mask) and ``(1, size, size)`` alpha, floats.
    """
    h, w = int(rgb.shape[1]), int(rgb.shape[2])
    s = size / max(h, w)
    nh, nw = max(1, min(size, round(h * s))), max(1, min(size, round(w * s)))
    a = mask[0].numpy().astype(np.float32)
    x = np.concatenate([(rgb.numpy() * a).transpose(1, 2, 0), a[:, :, None]], axis=2)
    interp = cv2.INTER_AREA if nh < h else cv2.INTER_LINEAR
    x = np.clip(cv2.resize(x, (nw, nh), interpolation=interp), 0.0, 1.0)
    out = np.zeros((size, size, 4), np.float32)
    y0, x0 = (size - nh) // 2, (size - nw) // 2
    out[y0 : y0 + nh, x0 : x0 + nw] = x
    alpha = out[:, :, 3:]
    colour = np.where(alpha > 0, out[:, :, :3] / np.maximum(alpha, 1e-6), 0.0)
    return (
        torch.from_numpy(np.clip(colour, 0, 1).transpose(2, 0, 1).copy()),
        torch.from_numpy(alpha.transpose(2, 0, 1).copy()),
    )


@dataclass
class CutoutBank:
    """A bank of cut-outs on ``(S, S)`` canvases.

    Attributes:
        rgb: ``(N, 3, S, S)`` uint8 colours.
        mask: ``(N, 1, S, S)`` uint8 alpha.
        class_names: the class of each cut-out.
        records: per cut-out ``{"source", "image_id", "image", "object_id", "class_name"}``.
    """

    rgb: Tensor
    mask: Tensor
    class_names: list[str] = field(default_factory=list)
    records: list[dict[str, Any]] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.rgb.shape[0])

    def to(self, device: torch.device | str) -> CutoutBank:
        """The same bank with its tensors on ``device``."""
        return CutoutBank(self.rgb.to(device), self.mask.to(device), self.class_names, self.records)

    @classmethod
    def build(
        cls,
        items: Sequence[tuple[Source, ObjectRef]],
        size: int = 64,
        bad: BadSampleLog | None = None,
        max_cutouts: int | None = None,
        seed: int = 0,
        progress: bool = False,
    ) -> CutoutBank:
        """Load, crop and fit ``items`` (source, object) into a bank.

        Args:
            items: the objects and the sources that load them.
            size: canvas side ``S``.
            bad: bad-sample policy (default: raise).
            max_cutouts: keep a seeded random subset of at most this many objects.
            seed: seed of that subset.
            progress: show a progress bar.

        Raises:
            EmptySplitError: no object could be loaded.
        """
        bad = bad or BadSampleLog()
        chosen = list(items)
        if max_cutouts is not None and len(chosen) > max_cutouts:
            rng = random.Random(seed)
            picked = sorted(rng.sample(range(len(chosen)), max_cutouts))
            chosen = [chosen[i] for i in picked]
        groups: dict[tuple[int, str], list[tuple[Source, ObjectRef]]] = {}
        for src, obj in chosen:
            groups.setdefault((id(src), obj.image.key), []).append((src, obj))
        rgbs, masks, names, records = [], [], [], []
        bar = progress_bar(len(groups), "cut-outs", progress)
        for group in groups.values():
            src, ref = group[0][0], group[0][1].image
            objs = [o for _, o in group]
            try:
                crops = src.load_objects(ref, objs)
            except DataError as exc:
                bad.report(exc)
                crops = []
            for obj, (rgb, m) in zip(objs, crops, strict=False):
                c, a = fit_canvas(rgb, m, size)
                rgbs.append(_to_uint8(c))
                masks.append(_to_uint8(a))
                names.append(obj.class_name)
                records.append(
                    {
                        "source": src.name,
                        "image_id": ref.image_id,
                        "image": ref.key,
                        "object_id": obj.object_id,
                        "class_name": obj.class_name,
                    }
                )
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        if not rgbs:
            raise EmptySplitError("no cut-out could be made: the sources list no usable object")
        return cls(torch.stack(rgbs), torch.stack(masks), names, records)


def _to_uint8(x: Tensor) -> Tensor:
    return torch.from_numpy(np.rint(x.numpy() * 255.0).astype(np.uint8))


def progress_bar(total: int, desc: str, enabled: bool) -> Any:
    """A tqdm bar when ``enabled``, else ``None``."""
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, leave=False)


class LazyBanks(dict[str, CutoutBank]):
    """Cut-out banks by split (``train``, ``val``), each built by ``build`` on first access."""

    def __init__(self, build: Callable[[str], CutoutBank]) -> None:
        super().__init__()
        self._build = build

    def __missing__(self, split: str) -> CutoutBank:
        bank = self[split] = self._build(split)
        return bank
