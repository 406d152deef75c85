"""Writing images: PNG files and image grids (OpenCV; no PIL needed).

The one home of image output. Tensors are float ``(C, H, W)`` in ``[0, 1]``, RGB; arrays
handed to :func:`write_uint8` are already 8-bit in OpenCV's channel order (BGR). Reading
image files lives in :mod:`blindkit.data.io`.

Example:
    >>> import torch
    >>> grid = make_grid(torch.rand(6, 3, 8, 8), nrow=3)
    >>> tuple(grid.shape)
    (3, 22, 32)
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import Tensor

__all__ = ["make_grid", "to_uint8", "write_png", "write_uint8"]


def to_uint8(x: Tensor) -> np.ndarray:
    """``(C, H, W)`` float in ``[0, 1]`` to ``(H, W, C)`` uint8 in OpenCV's channel order."""
    arr = (x.detach().float().clamp(0, 1).cpu() * 255.0).round().to(torch.uint8).numpy()
    arr = arr.transpose(1, 2, 0)
    if arr.shape[2] == 3:
        arr = arr[:, :, ::-1]
    elif arr.shape[2] == 4:
        arr = arr[:, :, [2, 1, 0, 3]]
    return np.ascontiguousarray(arr)


def write_uint8(path: str | os.PathLike[str], pixels: np.ndarray) -> Path:
    """Write ``(H, W[, C])`` uint8 pixels in OpenCV's channel order; returns the path.

    The format follows the file name's suffix (``.png``); missing parent folders are made.

    Raises:
        OSError: naming the file, when it cannot be written.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    try:
        written = cv2.imwrite(str(p), pixels)
    except cv2.error as exc:  # e.g. a suffix OpenCV has no writer for
        why = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), "OpenCV error")
        raise OSError(f"cannot write {p}: {why}") from None
    if not written:
        raise OSError(f"cannot write {p}")
    return p


def write_png(path: str | os.PathLike[str], x: Tensor) -> Path:
    """Write ``(C, H, W)`` float in ``[0, 1]`` (C in 1, 3, 4) as an 8-bit PNG; returns the path."""
    p = Path(path)
    if x.ndim != 3 or x.shape[0] not in (1, 3, 4):
        raise ValueError(
            f"write_png({p}): expected (C, H, W) with C in 1, 3, 4, got {tuple(x.shape)}"
        )
    return write_uint8(p, to_uint8(x))


def make_grid(images: Tensor, nrow: int, pad: int = 2) -> Tensor:
    """Tile ``(N, C, H, W)`` images into a ``(3, H', W')`` grid with ``nrow`` per row.

    Tiles are separated and framed by ``pad`` white pixels; one-channel images are shown grey.
    """
    n, c, h, w = images.shape
    if c == 1:
        images = images.expand(n, 3, h, w)
    ncol = (n + nrow - 1) // nrow
    grid = torch.ones(3, ncol * (h + pad) + pad, nrow * (w + pad) + pad)
    for i in range(n):
        r, q = divmod(i, nrow)
        y, x = pad + r * (h + pad), pad + q * (w + pad)
        grid[:, y : y + h, x : x + w] = images[i, :3]
    return grid
