"""The learnable homoscedastic pose loss of Kendall and Cipolla (CVPR 2017)."""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor, nn

__all__ = ["HomoscedasticPoseLoss"]


class HomoscedasticPoseLoss(nn.Module):
    """``L = L_t exp(-s_x) + s_x + L_q exp(-s_q) + s_q`` with learnable ``s_x``, ``s_q``.

    ``L_t`` and ``L_q`` are the batch means of the per-sample ``norm``-norms of the
    translation and log-quaternion residuals; ``s = log sigma^2`` balances them without a
    hand-tuned weight.

    Args:
        s_x: initial translation log-variance (the paper's 0).
        s_q: initial rotation log-variance (the paper's -3).
        learnable: learn ``s_x`` and ``s_q`` (otherwise a fixed weighting).
        norm: 1 or 2, the residual norm (Kendall et al. found L1 best).

    Example:
        >>> loss = HomoscedasticPoseLoss()
        >>> out = loss(torch.zeros(2, 3), torch.zeros(2, 3), torch.ones(2, 3), torch.zeros(2, 3))
        >>> round(float(out[0]), 3)  # L_t = 3, L_q = 0: 3 * e^0 + 0 + 0 * e^3 - 3
        0.0
    """

    def __init__(
        self, s_x: float = 0.0, s_q: float = -3.0, learnable: bool = True, norm: Literal[1, 2] = 1
    ) -> None:
        super().__init__()
        if norm not in (1, 2):
            raise ValueError(f"norm must be 1 or 2, got {norm}")
        self.s_x = nn.Parameter(torch.tensor(float(s_x)), requires_grad=learnable)
        self.s_q = nn.Parameter(torch.tensor(float(s_q)), requires_grad=learnable)
        self.norm = norm

    def forward(
        self, pred_t: Tensor, pred_logq: Tensor, true_t: Tensor, true_logq: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Return ``(L, L_t, L_q)``."""
        l_t = torch.linalg.vector_norm(pred_t - true_t, ord=self.norm, dim=-1).mean()
        l_q = torch.linalg.vector_norm(pred_logq - true_logq, ord=self.norm, dim=-1).mean()
        total = l_t * torch.exp(-self.s_x) + self.s_x + l_q * torch.exp(-self.s_q) + self.s_q
        return total, l_t, l_q
