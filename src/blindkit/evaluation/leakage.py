"""Latent leakage: how much of the pasted object reaches the latent codes.

A perfectly blind encoder maps ``x_c'`` to the latent of ``x_c``: ``e_c' = e_c``. For each
level of the VQ-VAE-2 (top grid ``H/8``, bottom grid ``H/4``) this module measures, per
image,

* the mean absolute difference ``|e_c' - e_c|`` of the quantised maps (exactly zero in
  cells whose code index agrees), and
* the fraction of grid cells whose code index is the same for ``x_c`` and ``x_c'``,

inside the mask, outside it and over the whole grid. The mask is brought to each grid as
the **fraction of each cell that M covers** (area average), and that fraction weighs the
cell (``1 - fraction`` outside), the same convention as the image metrics. Differences
outside M are expected near the object (receptive fields are wider than a cell); far from
it they mean the object changed the code of unrelated content.

The **latent shift ratio** puts the shift on a scale: ``mean |e(x_c') - e(x_c)|`` over the
whole latent, divided by ``mean |e(x_i) - e(x_j)|`` over pairs of *different* held-out images
(neighbours in a batch whose clean latents differ). 0 is perfectly blind; it is comparable
between networks whose latents have different scales.

:class:`LatentLeakage` accumulates these as a ``torchmetrics.Metric``: per-image figures in
list states (``"cat"``), the shift and spread as float64 sums, counts as sums, so it
accumulates over batches and synchronises across DDP ranks. The spread pairs neighbours
*within* a batch, so the shift ratio depends on how the images were batched; the region
figures do not.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor
from torchmetrics import Metric

from blindkit.evaluation.metrics import (
    REGIONS,
    fsum_mean,
    region_weights,
    weighted_mean,
)
from blindkit.models.vqvae2 import VQVAE2Encoding

__all__ = ["LEVELS", "LatentLeakage", "grid_mask", "latent_leakage"]

LEVELS: tuple[str, ...] = ("top", "bottom")


def grid_mask(mask: Tensor, size: tuple[int, int] | torch.Size) -> Tensor:
    """The fraction of each latent cell covered by ``mask``: ``(B, 1, h, w)`` in ``[0, 1]``."""
    return F.adaptive_avg_pool2d(mask.float().clamp(0, 1), (int(size[0]), int(size[1])))


def _levels(enc: VQVAE2Encoding) -> dict[str, tuple[Tensor, Tensor]]:
    return {
        "top": (enc.quant_top, enc.indices_top),
        "bottom": (enc.quant_bottom, enc.indices_bottom),
    }


def latent_leakage(
    clean: VQVAE2Encoding, overlay: VQVAE2Encoding, mask: Tensor
) -> dict[str, dict[str, dict[str, Tensor]]]:
    """Per-image latent differences between ``x_c`` and ``x_c'``.

    Args:
        clean: the encoding of ``x_c`` (``VQVAE2.encode(x_c, update=False)``).
        overlay: the encoding of ``x_c'``.
        mask: ``(B, 1, H, W)`` the overlay mask at image resolution.

    Returns:
        ``{level: {region: {"abs_diff", "identical", "area"}}}``, each ``(B,)``; ``area`` is in
        image pixels (cell weight times the cell's pixel count).
    """
    out: dict[str, dict[str, dict[str, Tensor]]] = {}
    clean_levels, over_levels = _levels(clean), _levels(overlay)
    for level in LEVELS:
        q_c, i_c = clean_levels[level]
        q_o, i_o = over_levels[level]
        frac = grid_mask(mask, q_c.shape[-2:])
        cell_pixels = (mask.shape[-2] / q_c.shape[-2]) * (mask.shape[-1] / q_c.shape[-1])
        same = (i_c == i_o).unsqueeze(1)
        # Zero wherever the code index agrees: the straight-through maps carry rounding noise.
        diff = (q_o.detach().float() - q_c.detach().float()).abs() * (~same)
        out[level] = {}
        for region in REGIONS:
            w = region_weights(frac, region)  # type: ignore[arg-type]
            abs_diff, area = weighted_mean(diff, w)
            identical, _ = weighted_mean(same.float(), w)
            out[level][region] = {
                "abs_diff": abs_diff,
                "identical": identical,
                "area": area * cell_pixels,
            }
    return out


_STATS = ("abs_diff", "identical")


def _key(stat: str, level: str, region: str) -> str:
    return f"{stat}_{level}_{region}"


class LatentLeakage(Metric):
    """Averages :func:`latent_leakage` over images, skipping empty regions; the shift ratio.

    :meth:`compute` returns the same dict as :meth:`summary`.

    Args:
        min_area: a region covering fewer image pixels than this is skipped for that image.
        kwargs: ``torchmetrics.Metric`` options (``process_group``, ...).
    """

    is_differentiable = False
    full_state_update = False
    higher_is_better: bool | None = None
    n_images: Tensor
    shift_sum: Tensor
    shift_n: Tensor
    spread_sum: Tensor
    spread_n: Tensor

    def __init__(self, min_area: float = 1.0, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.min_area = float(min_area)
        for stat in _STATS:
            for level in LEVELS:
                for region in REGIONS:
                    self.add_state(_key(stat, level, region), default=[], dist_reduce_fx="cat")
        for level in LEVELS:
            self.add_state(f"scale_{level}", default=[], dist_reduce_fx="cat")
        for region in REGIONS:
            self.add_state(f"skipped_{region}", default=_zero(torch.long), dist_reduce_fx="sum")
        self.add_state("n_images", default=_zero(torch.long), dist_reduce_fx="sum")
        # sum |e_c' - e_c| over images, images, sum of neighbour spreads, neighbour pairs
        self.add_state("shift_sum", default=_zero(torch.float64), dist_reduce_fx="sum")
        self.add_state("shift_n", default=_zero(torch.long), dist_reduce_fx="sum")
        self.add_state("spread_sum", default=_zero(torch.float64), dist_reduce_fx="sum")
        self.add_state("spread_n", default=_zero(torch.long), dist_reduce_fx="sum")

    def update(self, clean: VQVAE2Encoding, overlay: VQVAE2Encoding, mask: Tensor) -> None:
        """Add one batch: the encodings of ``x_c`` and ``x_c'`` and the image-size mask."""
        per_image = latent_leakage(clean, overlay, mask)
        self.n_images += mask.shape[0]
        for level in LEVELS:
            for region in REGIONS:
                fig = per_image[level][region]
                keep = fig["area"] >= self.min_area
                if level == LEVELS[0]:
                    name = f"skipped_{region}"
                    setattr(self, name, getattr(self, name) + (~keep).sum())
                for stat in _STATS:
                    getattr(self, _key(stat, level, region)).append(fig[stat][keep])
        for level, (q_c, _) in _levels(clean).items():
            getattr(self, f"scale_{level}").append(q_c.detach().float().abs().flatten(1).mean(1))
        e_c, e_o = clean.latent().detach().float(), overlay.latent().detach().float()
        self.shift_sum += (e_o - e_c).abs().flatten(1).mean(1).sum().double()
        self.shift_n += e_c.shape[0]
        if e_c.shape[0] > 1:
            between = (e_c[1:] - e_c[:-1]).abs().flatten(1).mean(1)
            differ = between > 0  # the same background pasted twice is no pair of images
            self.spread_sum += between[differ].sum().double()
            self.spread_n += differ.sum()

    def shift_ratio(self) -> float | None:
        """The latent shift ratio (``None`` without two different images)."""
        n_shift, n_pairs = int(self.shift_n), int(self.spread_n)
        shift, spread = float(self.shift_sum), float(self.spread_sum)
        if n_shift == 0 or n_pairs == 0 or spread <= 0:
            return None
        return (shift / n_shift) / (spread / n_pairs)

    def compute(self) -> dict[str, object]:
        """The figures of :meth:`summary` (synchronised across ranks under DDP)."""
        return self._figures()

    def summary(self) -> dict[str, object]:
        """JSON-ready figures.

        Returns:
            ``{"latent_abs_diff": {level: {region: float|None}}, "identical_codes": {...},
            "latent_abs_mean": {level: float|None}, "latent_shift_ratio": float|None,
            "n_images": int, "skipped": {region: int}}``.
            ``latent_abs_mean`` is the mean ``|e_c|``, the scale ``latent_abs_diff`` is read
            against; ``latent_shift_ratio`` the shift over the spread between images.
        """
        return self.compute()

    def _figures(self) -> dict[str, object]:
        def table(stat: str) -> dict[str, dict[str, float | None]]:
            return {
                lv: {r: fsum_mean(getattr(self, _key(stat, lv, r))) for r in REGIONS}
                for lv in LEVELS
            }

        return {
            "latent_abs_diff": table("abs_diff"),
            "identical_codes": table("identical"),
            "latent_abs_mean": {lv: fsum_mean(getattr(self, f"scale_{lv}")) for lv in LEVELS},
            "latent_shift_ratio": self.shift_ratio(),
            "n_images": int(self.n_images),
            "skipped": {r: int(getattr(self, f"skipped_{r}")) for r in REGIONS},
        }


def _zero(dtype: torch.dtype) -> Tensor:
    return torch.tensor(0, dtype=dtype)
