"""Pose errors: translation (metres, 6-DoF and 2-D) and rotation (degrees), and their medians.

The median of an even number of errors is the mean of the two middle ones (the usual
definition, ``torch.quantile(x, 0.5)``), not ``torch.median``'s lower middle value.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from blindkit.downstream.pose import quat_angle_deg

__all__ = ["PoseErrors", "median", "pose_errors"]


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
