"""Masked image metrics: L1, MSE and PSNR inside a mask, outside it, and over the whole image.

The paper's Table IV compares ``D(E(x_c'))`` with ``x_c`` **inside M**, the region the
pasted object covered. Every metric here is a per-image figure normalised by the area that
counts: with weights ``w`` (``M``, ``1 - M`` or ones),

* ``L1  = sum(w * |a - b|) / (sum(w) * C)``
* ``MSE = sum(w * (a - b)^2) / (sum(w) * C)``
* ``PSNR = 10 * log10(R^2 / MSE)`` with data range ``R = 1`` (images in ``[0, 1]``),

so pixels outside the region are never counted as zero-error observations. An image whose
region has less than ``min_area`` pixels of weight (an empty mask) has no figure for that
region: it is skipped and counted, not scored. Means over images are plain means of the
per-image figures (the PSNR mean is the mean of per-image PSNRs, the usual convention).

PSNR of an exact match is infinite; it is capped at :data:`PSNR_CAP_DB` (an MSE floor of
``1e-10``) so that means and JSON stay finite.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Literal

import torch
from torch import Tensor

__all__ = [
    "DATA_RANGE",
    "METRICS",
    "PSNR_CAP_DB",
    "REGIONS",
    "MetricMeans",
    "Region",
    "RegionAccumulator",
    "masked_l1",
    "masked_mse",
    "psnr_from_mse",
    "region_metrics",
    "region_weights",
    "weighted_mean",
]

#: Images are floats in ``[0, 1]``: the PSNR peak value.
DATA_RANGE = 1.0
#: PSNR of an exact match (MSE below ``1e-10``) is reported as this many dB.
PSNR_CAP_DB = 100.0
REGIONS: tuple[str, ...] = ("inside", "outside", "whole")
METRICS: tuple[str, ...] = ("l1", "mse", "psnr")
Region = Literal["inside", "outside", "whole"]


def _check(pred: Tensor, target: Tensor, weight: Tensor) -> None:
    if pred.shape != target.shape or pred.ndim != 4:
        raise ValueError(
            f"pred and target must both be (B, C, H, W); got {tuple(pred.shape)} and "
            f"{tuple(target.shape)}"
        )
    b, _, h, w = pred.shape
    if weight.shape != (b, 1, h, w):
        raise ValueError(f"weight must be (B, 1, H, W) = {(b, 1, h, w)}, got {tuple(weight.shape)}")


def weighted_mean(values: Tensor, weight: Tensor) -> tuple[Tensor, Tensor]:
    """Per-image ``sum(w * v) / (sum(w) * C)`` and the per-image area ``sum(w)``.

    Args:
        values: ``(B, C, H, W)``.
        weight: ``(B, 1, H, W)``, broadcast over the channels.

    Returns:
        ``(mean, area)``, both ``(B,)``. Where the area is zero the mean is 0 and meaningless.
    """
    area = weight.float().flatten(1).sum(1)
    total = (values.float() * weight.float()).flatten(1).sum(1)
    return total / (area * values.shape[1]).clamp_min(1e-12), area


def masked_l1(pred: Tensor, target: Tensor, weight: Tensor) -> tuple[Tensor, Tensor]:
    """Per-image mean absolute error over the weighted pixels.

    Args:
        pred: ``(B, C, H, W)``.
        target: ``(B, C, H, W)``.
        weight: ``(B, 1, H, W)`` per-pixel weight in ``[0, 1]`` (a mask, its complement or ones).

    Returns:
        ``(l1, area)``, both ``(B,)``: ``sum(w |pred - target|) / (sum(w) C)`` and ``sum(w)``.
        Where the area is zero the L1 is meaningless (0 / eps); callers skip those images.
    """
    _check(pred, target, weight)
    return weighted_mean((pred.float() - target.float()).abs(), weight)


def masked_mse(pred: Tensor, target: Tensor, weight: Tensor) -> tuple[Tensor, Tensor]:
    """Per-image mean squared error over the weighted pixels; see :func:`masked_l1`."""
    _check(pred, target, weight)
    return weighted_mean((pred.float() - target.float()).pow(2), weight)


def psnr_from_mse(mse: Tensor, data_range: float = DATA_RANGE) -> Tensor:
    """``10 log10(R^2 / MSE)`` in dB, capped at :data:`PSNR_CAP_DB` for an exact match."""
    floor = data_range**2 * 10 ** (-PSNR_CAP_DB / 10)
    return 10.0 * torch.log10(data_range**2 / mse.clamp_min(floor))


def region_weights(mask: Tensor, region: Region) -> Tensor:
    """The weight map of a region: ``M`` inside, ``1 - M`` outside, ones for the whole image."""
    m = mask.float().clamp(0, 1)
    if region == "inside":
        return m
    if region == "outside":
        return 1.0 - m
    return torch.ones_like(m)


def region_metrics(
    pred: Tensor,
    target: Tensor,
    mask: Tensor,
    data_range: float = DATA_RANGE,
) -> dict[str, dict[str, Tensor]]:
    """Per-image L1, MSE, PSNR and area for every region.

    Args:
        pred: ``(B, C, H, W)`` restored images (e.g. ``D(E(x_c'))``), in ``[0, 1]``.
        target: ``(B, C, H, W)`` the clean images ``x_c``.
        mask: ``(B, 1, H, W)`` the overlay mask ``M``.
        data_range: peak value of the images.

    Returns:
        ``{region: {"l1": (B,), "mse": (B,), "psnr": (B,), "area": (B,)}}``.
    """
    out: dict[str, dict[str, Tensor]] = {}
    for region in REGIONS:
        w = region_weights(mask, region)  # type: ignore[arg-type]
        l1, area = masked_l1(pred, target, w)
        mse, _ = masked_mse(pred, target, w)
        out[region] = {"l1": l1, "mse": mse, "psnr": psnr_from_mse(mse, data_range), "area": area}
    return out


@dataclass
class MetricMeans:
    """Means over the scored images of one region.

    Attributes:
        l1: mean L1, ``None`` when no image was scored.
        mse: mean MSE.
        psnr: mean of per-image PSNRs (dB).
        n: images scored.
        skipped: images skipped because the region was empty.
    """

    l1: float | None
    mse: float | None
    psnr: float | None
    n: int
    skipped: int

    def as_dict(self) -> dict[str, float | int | None]:
        """JSON-ready dict."""
        return {
            "l1": self.l1,
            "mse": self.mse,
            "psnr": self.psnr,
            "n": self.n,
            "skipped": self.skipped,
        }


@dataclass
class RegionAccumulator:
    """Collects per-image figures of one method over batches and averages them.

    Args:
        min_area: a region with less total weight (pixels) than this is empty and skipped.
    """

    min_area: float = 1.0
    values: dict[str, dict[str, list[float]]] = field(
        default_factory=lambda: {r: {m: [] for m in METRICS} for r in REGIONS}
    )
    skipped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REGIONS, 0))

    def update(self, per_image: dict[str, dict[str, Tensor]]) -> None:
        """Add one batch of :func:`region_metrics` output; empty regions are counted, not scored."""
        for region in REGIONS:
            figures = per_image[region]
            keep = figures["area"] >= self.min_area
            self.skipped[region] += int((~keep).sum())
            for m in METRICS:
                self.values[region][m].extend(figures[m][keep].double().tolist())

    def means(self) -> dict[str, MetricMeans]:
        """``{region: MetricMeans}``."""
        return {
            r: MetricMeans(
                l1=_mean(self.values[r]["l1"]),
                mse=_mean(self.values[r]["mse"]),
                psnr=_mean(self.values[r]["psnr"]),
                n=len(self.values[r]["l1"]),
                skipped=self.skipped[r],
            )
            for r in REGIONS
        }


def _mean(values: Iterable[float]) -> float | None:
    vals = list(values)
    if not vals:
        return None
    out = math.fsum(vals) / len(vals)
    return float(out)
