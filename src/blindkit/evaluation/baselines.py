"""Baseline rows of the blindness table: ways to restore ``x_c`` from ``x_c'``, with or without M.

Every restorer maps ``(x_c', M) -> x̂_c`` on a batch. Whether it *reads* the mask is part of
its identity (:attr:`Restorer.uses_mask`): the paper's point is that a blind network
without the mask competes with inpainting given the mask, so the table says which is which.
The networks' own rows (``D(E(x_c'))``, no mask) are computed by the evaluation runner,
which also reads their latents.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Literal

import cv2
import numpy as np
import torch
from torch import Tensor

__all__ = ["IdentityRestorer", "OpenCVInpainter", "Restorer"]


class Restorer(ABC):
    """Base of the restorers.

    Attributes:
        key: short identifier used in ``metrics.json``.
        label: the row label of the report.
        uses_mask: whether the restorer is given M.
    """

    key: str = "restorer"
    label: str = "restorer"
    uses_mask: bool = False

    @abstractmethod
    def __call__(self, overlay: Tensor, mask: Tensor) -> Tensor:
        """Restore a ``(B, C, H, W)`` batch in ``[0, 1]``; ``mask`` is ``(B, 1, H, W)``."""


class IdentityRestorer(Restorer):
    """``x_c'`` itself: the floor every method must beat inside M, and perfect outside it."""

    key, label, uses_mask = "identity", "Identity (x_c')", False

    def __call__(self, overlay: Tensor, mask: Tensor) -> Tensor:
        return overlay


_CV2_FLAGS = {"telea": cv2.INPAINT_TELEA, "navier_stokes": cv2.INPAINT_NS}
_CV2_LABELS = {"telea": "OpenCV Telea", "navier_stokes": "OpenCV Navier-Stokes"}


class OpenCVInpainter(Restorer):
    """``cv2.inpaint`` given the mask (Telea 2004 or Navier-Stokes, Bertalmio 2001).

    The image is quantised to 8 bits (what OpenCV inpaints), the mask thresholded at 0.5;
    pixels outside the mask come back as they went in (up to the 8-bit rounding).

    Args:
        method: ``"telea"`` or ``"navier_stokes"``.
        radius: the inpainting neighbourhood radius in pixels.
    """

    uses_mask = True

    def __init__(self, method: Literal["telea", "navier_stokes"] = "telea", radius: float = 3.0):
        if method not in _CV2_FLAGS:
            raise ValueError(f"method must be one of {sorted(_CV2_FLAGS)}, got {method!r}")
        self.method, self.radius = method, radius
        self.key, self.label = method, _CV2_LABELS[method]

    def __call__(self, overlay: Tensor, mask: Tensor) -> Tensor:
        if overlay.shape[1] not in (1, 3):
            raise ValueError(f"OpenCV inpainting needs 1 or 3 channels, got {overlay.shape[1]}")
        imgs = (overlay.detach().float().clamp(0, 1) * 255).round().to(torch.uint8).cpu().numpy()
        masks = (mask.detach().float() > 0.5).to(torch.uint8).cpu().numpy() * 255
        out = np.empty_like(imgs)
        for i in range(imgs.shape[0]):
            img = np.ascontiguousarray(imgs[i].transpose(1, 2, 0))
            res = cv2.inpaint(
                img, np.ascontiguousarray(masks[i, 0]), self.radius, _CV2_FLAGS[self.method]
            )
            out[i] = res.reshape(img.shape).transpose(2, 0, 1)
        return torch.from_numpy(out).to(overlay.device, torch.float32) / 255.0
