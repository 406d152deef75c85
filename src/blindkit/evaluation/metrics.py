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

The accumulators are ``torchmetrics.Metric`` s: :class:`RegionMetrics` (every region and
figure, what ``blindkit evaluate`` reports) and :class:`MaskedPSNR` (one region's PSNR, what
the validation of :class:`~blindkit.tasks.BlindTask` logs). They keep the per-image figures
in list states (``dist_reduce_fx="cat"``) and the skipped counts in sum states, so they
accumulate over batches and synchronise across DDP ranks; the means are taken with
``math.fsum`` of all per-image figures, so they do not depend on how the images were split
into batches or ranks. torchmetrics' own ``PeakSignalNoiseRatio(dim=(1, 2, 3))`` gives the
whole-image PSNR only up to float rounding and without the cap, so it is not used for the
report's figures (``tests/evaluation/test_eval_metrics.py`` compares the two).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import torch
from torch import Tensor
from torchmetrics import Metric

__all__ = [
    "DATA_RANGE",
    "METRICS",
    "PSNR_CAP_DB",
    "REGIONS",
    "MaskedPSNR",
    "MetricMeans",
    "Region",
    "RegionMetrics",
    "per_image_l1",
    "per_image_mse",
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


def per_image_l1(pred: Tensor, target: Tensor, weight: Tensor) -> tuple[Tensor, Tensor]:
    """Per-image mean absolute error over the weighted pixels (a figure per image, not a loss).

    Not the loss :func:`blindkit.losses.masked_mse` (one scalar over the batch, arguments
    ``(target, pred, weight)``): these return one figure per image and its area.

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


def per_image_mse(pred: Tensor, target: Tensor, weight: Tensor) -> tuple[Tensor, Tensor]:
    """Per-image mean squared error over the weighted pixels; see :func:`per_image_l1`."""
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
        l1, area = per_image_l1(pred, target, w)
        mse, _ = per_image_mse(pred, target, w)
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


def cat_state(state: list[Tensor] | Tensor) -> Tensor:
    """A list state as one flat tensor (after a DDP sync it is a tensor already)."""
    if isinstance(state, Tensor):
        return state.flatten()
    if not state:
        return torch.zeros(0)
    return torch.cat([s.flatten() for s in state])


def fsum_mean(state: list[Tensor] | Tensor) -> float | None:
    """``math.fsum`` mean of a list state (``None`` when empty): exact, order-independent."""
    values = cat_state(state).double().tolist()
    if not values:
        return None
    return float(math.fsum(values) / len(values))


class _PerImageMetric(Metric):
    """Shared settings: per-image figures, never differentiated."""

    is_differentiable = False
    full_state_update = False
    higher_is_better: bool | None = None

    def _add_list(self, name: str) -> None:
        self.add_state(name, default=[], dist_reduce_fx="cat")

    def _add_count(self, name: str) -> None:
        self.add_state(name, default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def _list(self, name: str) -> list[Tensor] | Tensor:
        return getattr(self, name)

    def _append(self, name: str, values: Tensor) -> None:
        state = getattr(self, name)
        state.append(values.detach())

    def _add(self, name: str, count: Tensor) -> None:
        setattr(self, name, getattr(self, name) + count)

    def _count(self, name: str) -> int:
        return int(getattr(self, name))


class RegionMetrics(_PerImageMetric):
    """L1, MSE and PSNR inside M, outside M and over the whole image, averaged over images.

    Each :meth:`update` takes a batch of restorations, clean images and masks and keeps every
    scored image's figures (:func:`region_metrics`); an image whose region has less than
    ``min_area`` pixels of weight is counted in ``skipped`` for that region, not scored.
    :meth:`compute` returns ``{region: MetricMeans}``.

    Args:
        min_area: a region with less total weight (pixels) than this is empty and skipped.
        data_range: peak value of the images.
        kwargs: ``torchmetrics.Metric`` options (``process_group``, ``sync_on_compute``, ...).

    Example:
        >>> import torch
        >>> metric = RegionMetrics()
        >>> mask = torch.zeros(2, 1, 8, 8)
        >>> mask[0, :, :4] = 1  # the second image has no region inside M
        >>> metric.update(torch.full((2, 3, 8, 8), 0.1), torch.zeros(2, 3, 8, 8), mask)
        >>> means = metric.compute()
        >>> round(means["inside"].psnr, 6), means["inside"].n, means["inside"].skipped
        (20.0, 1, 1)
    """

    def __init__(self, min_area: float = 1.0, data_range: float = DATA_RANGE, **kwargs: Any):
        super().__init__(**kwargs)
        self.min_area, self.data_range = float(min_area), float(data_range)
        for region in REGIONS:
            for m in METRICS:
                self._add_list(f"{region}_{m}")
            self._add_count(f"{region}_skipped")

    def update(self, pred: Tensor, target: Tensor, mask: Tensor) -> None:
        """Add one batch: ``(B, C, H, W)`` restorations and clean images, ``(B, 1, H, W)`` M."""
        per_image = region_metrics(pred, target, mask, self.data_range)
        for region in REGIONS:
            figures = per_image[region]
            keep = figures["area"] >= self.min_area
            self._add(f"{region}_skipped", (~keep).sum())
            for m in METRICS:
                self._append(f"{region}_{m}", figures[m][keep])

    def compute(self) -> dict[str, MetricMeans]:
        """``{region: MetricMeans}``: means of the per-image figures of the scored images."""
        return {
            r: MetricMeans(
                l1=fsum_mean(self._list(f"{r}_l1")),
                mse=fsum_mean(self._list(f"{r}_mse")),
                psnr=fsum_mean(self._list(f"{r}_psnr")),
                n=int(cat_state(self._list(f"{r}_l1")).numel()),
                skipped=self._count(f"{r}_skipped"),
            )
            for r in REGIONS
        }

    def means(self) -> dict[str, MetricMeans]:
        """The same as :meth:`compute`."""
        return self.compute()


class MaskedPSNR(_PerImageMetric):
    """The mean over images of the per-image PSNR of one region (capped at 100 dB).

    The figure of :class:`RegionMetrics` for one region, as a tensor that Lightning can log
    (``self.log(name, metric)``): what :class:`~blindkit.tasks.BlindTask` logs as
    ``val/psnr_inside`` and ``val/psnr_outside``. Images whose region has less than
    ``min_area`` pixels of weight are skipped and counted (:attr:`skipped_images`).
    :meth:`compute` is NaN before any image was scored.

    Args:
        region: ``"inside"`` (M), ``"outside"`` (1 - M) or ``"whole"``.
        min_area: a region with less total weight (pixels) than this is skipped.
        data_range: peak value of the images.
        kwargs: ``torchmetrics.Metric`` options.
    """

    higher_is_better = True

    def __init__(
        self,
        region: Region = "inside",
        min_area: float = 1.0,
        data_range: float = DATA_RANGE,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        if region not in REGIONS:
            raise ValueError(f"region must be one of {REGIONS}, got {region!r}")
        self.region: Region = region
        self.min_area, self.data_range = float(min_area), float(data_range)
        self._add_list("psnr")
        self._add_count("skipped")

    def update(self, pred: Tensor, target: Tensor, mask: Tensor) -> None:
        """Add one batch: ``(B, C, H, W)`` predictions and targets, ``(B, 1, H, W)`` M."""
        mse, area = per_image_mse(pred, target, region_weights(mask, self.region))
        keep = area >= self.min_area
        self._add("skipped", (~keep).sum())
        self._append("psnr", psnr_from_mse(mse, self.data_range)[keep])

    def compute(self) -> Tensor:
        """The mean PSNR in dB (a float32 scalar; NaN when no image was scored)."""
        mean = fsum_mean(self._list("psnr"))
        return torch.tensor(float("nan") if mean is None else mean, device=self.device)

    @property
    def skipped_images(self) -> int:
        """Images skipped so far (on this process) because their region was empty."""
        return self._count("skipped")
