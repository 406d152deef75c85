"""Pose errors: translation (metres, 6-DoF and 2-D) and rotation (degrees), and their medians.

The median of an even number of errors is the mean of the two middle ones (the usual
definition, ``torch.quantile(x, 0.5)``), not ``torch.median``'s lower middle value.

:class:`PoseErrorMetric` gathers the per-frame errors of :func:`pose_errors` over batches as
a ``torchmetrics.Metric``: a median needs every value, so the errors are list states
(``dist_reduce_fx="cat"``), gathered from every DDP rank before the median is taken.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from blindkit.downstream.pose import quat_angle_deg

__all__ = ["PoseErrorMetric", "PoseErrors", "median", "pose_errors"]

_FIELDS = ("translation", "translation_2d", "rotation")


def median(x: Tensor) -> float:
    """The median of ``x`` (mean of the two middle values when ``len(x)`` is even)."""
    if x.numel() == 0:
        raise ValueError("median of an empty set of errors")
    return float(torch.quantile(x.detach().double().flatten(), 0.5))


@dataclass
class PoseErrors:
    """Per-frame errors of pose predictions.

    Attributes:
        translation: ``(N,)`` Euclidean position error in 3-D (metres), the 6-DoF figure.
        translation_2d: ``(N,)`` position error in the ground plane (x, y).
        rotation: ``(N,)`` angle of the relative rotation (degrees).
    """

    translation: Tensor
    translation_2d: Tensor
    rotation: Tensor

    def __len__(self) -> int:
        return int(self.translation.numel())

    def summary(self) -> dict[str, float]:
        """Medians and means of the errors.

        Returns:
            ``median_t``, ``mean_t``, ``median_t2d``, ``mean_t2d``, ``median_rot``,
            ``mean_rot`` and ``n``.
        """
        return {
            "median_t": median(self.translation),
            "mean_t": float(self.translation.double().mean()),
            "median_t2d": median(self.translation_2d),
            "mean_t2d": float(self.translation_2d.double().mean()),
            "median_rot": median(self.rotation),
            "mean_rot": float(self.rotation.double().mean()),
            "n": float(len(self)),
        }


def pose_errors(pred_t: Tensor, pred_q: Tensor, true_t: Tensor, true_q: Tensor) -> PoseErrors:
    """Errors of ``(N, 3)`` positions and ``(N, 4)`` quaternions against the truth.

    Raises:
        ValueError: the shapes do not match.
    """
    if pred_t.shape != true_t.shape or pred_t.shape[-1] != 3:
        raise ValueError(
            f"positions must both be (N, 3), got {tuple(pred_t.shape)} and {tuple(true_t.shape)}"
        )
    if pred_q.shape != true_q.shape or pred_q.shape[-1] != 4:
        raise ValueError(
            f"quaternions must both be (N, 4), got {tuple(pred_q.shape)} and {tuple(true_q.shape)}"
        )
    pred_t, pred_q = pred_t.detach(), pred_q.detach()
    diff = (pred_t - true_t).double()
    return PoseErrors(
        translation=diff.norm(dim=-1),
        translation_2d=diff[..., :2].norm(dim=-1),
        rotation=quat_angle_deg(pred_q.double(), true_q.double()),
    )


class PoseErrorMetric(Metric):
    """Per-frame pose errors gathered over batches (and DDP ranks); medians at the end.

    :meth:`compute` returns the :class:`PoseErrors` of every frame seen, so
    ``metric.compute().summary()`` is ``pose_errors(all predictions).summary()``.

    Args:
        kwargs: ``torchmetrics.Metric`` options (``process_group``, ...).

    Example:
        >>> import torch
        >>> metric = PoseErrorMetric()
        >>> q = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
        >>> for dx in (1.0, 2.0, 4.0):
        ...     metric.update(torch.tensor([[dx, 0.0, 0.0]]), q, torch.zeros(1, 3), q)
        >>> metric.compute().summary()["median_t"]
        2.0
    """

    is_differentiable = False
    full_state_update = False
    higher_is_better = False
    translation: list[Tensor]
    translation_2d: list[Tensor]
    rotation: list[Tensor]

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        for name in _FIELDS:
            self.add_state(name, default=[], dist_reduce_fx="cat")
        # the errors are float64; a rank without frames sends an empty tensor of this dtype
        self.set_dtype(torch.float64)

    def update(self, pred_t: Tensor, pred_q: Tensor, true_t: Tensor, true_q: Tensor) -> None:
        """Add ``(B, 3)`` positions and ``(B, 4)`` quaternions and their truth."""
        errors = pose_errors(pred_t, pred_q, true_t, true_q)
        for name in _FIELDS:
            getattr(self, name).append(getattr(errors, name))

    def compute(self) -> PoseErrors:
        """The :class:`PoseErrors` of every frame (empty tensors before any update)."""

        def cat(state: list[Tensor] | Tensor) -> Tensor:
            if isinstance(state, Tensor):
                return state.flatten()
            if not state:
                return torch.zeros(0, dtype=torch.float64, device=self.device)
            return torch.cat([s.flatten() for s in state])

        return PoseErrors(*(cat(getattr(self, name)) for name in _FIELDS))
