"""Watching a Siamese run for the collapse that makes an encoder "blind" to everything.

The failure mode of the Siamese objective (``docs/blindness.md``) is an encoder that
satisfies L_l by discarding detail everywhere: the reconstruction outside M stops
improving while the latent term grows. :class:`CollapseMonitor` keeps window means of L_r
and L_l over training steps (cheap: one host read per window), says once, with the step,
when that pattern appears, and reports ``L_l`` at the end over its minimum, the figure
``blindkit experiment blindness`` tabulates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor

__all__ = ["CollapseMonitor", "latent_shift_ratio"]


def latent_shift_ratio(e_clean: Tensor, e_overlay: Tensor) -> Tensor:
    """``mean |e(x_c') - e(x_c)|`` over ``mean |e(x_i) - e(x_j)|`` for pairs of different images.

    The numerator is how far the pasted objects move the latent; the denominator how far
    the latent moves between two different images of the batch (image ``i`` against image
    ``i + 1``), the scale the shift is read against. 0 is perfectly blind; a non-blind
    encoder moves by a sizeable fraction of an image change. A batch of one image has no
    pair: the result is NaN.

    Args:
        e_clean: ``(B, C, h, w)`` latents of x_c.
        e_overlay: ``(B, C, h, w)`` latents of x_c'.
    """
    c, o = e_clean.detach().float(), e_overlay.detach().float()
    if c.shape[0] < 2:
        return torch.tensor(float("nan"))
    shift = (o - c).abs().mean()
    spread = (c - c.roll(1, 0)).abs().mean()
    return shift / spread.clamp_min(1e-12)


@dataclass
class CollapseMonitor:
    """Window means of L_r and L_l, a one-time collapse warning, and ``L_l`` end / minimum.

    Args:
        window: optimiser steps per window.
        patience: windows without an improvement of L_r (by ``min_improvement``) that, with
            L_l above ``growth`` times its minimum, raise the warning.
        growth: how many times its minimum L_l must be to count as growing.
        min_improvement: relative fall of L_r that counts as an improvement.
    """

    window: int = 50
    patience: int = 3
    growth: float = 2.0
    min_improvement: float = 0.01
    recon: list[float] = field(default_factory=list)
    latent: list[float] = field(default_factory=list)
    warned_at: int | None = None
    _sum_r: Tensor | None = None
    _sum_l: Tensor | None = None
    _count: int = 0

    def update(self, step: int, l_r: Tensor, l_l: Tensor, active: bool) -> str | None:
        """Add one training step; returns the warning text the first time collapse shows.

        Args:
            step: the optimiser step.
            l_r: L_r of the step.
            l_l: L_l of the step.
            active: whether the Siamese term is on (warm-up steps are not counted).
        """
        if not active:
            return None
        r, lat = l_r.detach().float(), l_l.detach().float()
        self._sum_r = r if self._sum_r is None else self._sum_r + r
        self._sum_l = lat if self._sum_l is None else self._sum_l + lat
        self._count += 1
        if self._count < self.window:
            return None
        assert self._sum_r is not None and self._sum_l is not None
        self.recon.append(float(self._sum_r) / self._count)
        self.latent.append(float(self._sum_l) / self._count)
        self._sum_r = self._sum_l = None
        self._count = 0
        return self._check(step)

    def _check(self, step: int) -> str | None:
        if self.warned_at is not None or len(self.recon) <= self.patience:
            return None
        before = min(self.recon[: -self.patience])
        recent = min(self.recon[-self.patience :])
        stalled = recent > before * (1.0 - self.min_improvement)
        l_min = min(self.latent)
        growing = self.latent[-1] > self.growth * max(l_min, 1e-12)
        if not (stalled and growing):
            return None
        self.warned_at = step
        return (
            f"step {step}: the reconstruction outside M (L_r) has not improved for "
            f"{self.patience * self.window} steps ({before:.4g} -> {self.recon[-1]:.4g}) while "
            f"L_l grew to {self.latent[-1] / max(l_min, 1e-12):.1f}x its minimum: the Siamese "
            "term is likely collapsing the encoder (it discards detail everywhere); see "
            "docs/blindness.md (lower omega, balance='gradnorm', latent_loss='code')"
        )

    def end_over_min(self) -> float | None:
        """Window-mean L_l of the last window over its smallest window mean (None: no window)."""
        if not self.latent:
            return None
        return self.latent[-1] / max(min(self.latent), 1e-12)

    def state_dict(self) -> dict[str, Any]:
        """Plain types, safe for ``torch.load(weights_only=True)``."""
        return {
            "window": self.window,
            "recon": list(self.recon),
            "latent": list(self.latent),
            "warned_at": self.warned_at,
            "loss_l_end_over_min": self.end_over_min(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore the windows saved by :meth:`state_dict`."""
        self.recon = [float(v) for v in state.get("recon", [])]
        self.latent = [float(v) for v in state.get("latent", [])]
        warned = state.get("warned_at")
        self.warned_at = None if warned is None else int(warned)
