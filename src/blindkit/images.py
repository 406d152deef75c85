r"""Writing images: PNG files and image grids (OpenCV; no PIL needed).

The one home of image output. Tensors are float ``(C, H, W)`` in ``[0, 1]``, RGB; arrays
handed to :func:`write_uint8` are already 8-bit in OpenCV's channel order (BGR). Reading
image files lives in :mod:`blindkit.data.io`.

OpenCV never sees a path: :func:`encode` makes the file's bytes in memory
(``cv2.imencode``) and :func:`blindkit.files.write_bytes` writes them (any name the OS takes,
atomic, the OS's reason on failure). Internal writers into fresh folders (staging folders,
logs) replace by default; commands pass ``overwrite=args.overwrite``.

Example:
    >>> import torch
    >>> grid = make_grid(torch.rand(6, 3, 8, 8), nrow=3)
    >>> tuple(grid.shape)
    (3, 22, 32)
    >>> encode(np.zeros((2, 2), np.uint8), ".png")[:4]
    b'\x89PNG'
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import Tensor

from blindkit.files import FileError, PathLike, check_new, shown, write_bytes

__all__ = ["encode", "make_grid", "to_uint8", "write_png", "write_uint8"]


def to_uint8(x: Tensor) -> np.ndarray:
    """``(C, H, W)`` float in ``[0, 1]`` to ``(H, W, C)`` uint8 in OpenCV's channel order."""
    arr = (x.detach().float().clamp(0, 1).cpu() * 255.0).round().to(torch.uint8).numpy()
    arr = arr.transpose(1, 2, 0)
    if arr.shape[2] == 3:
        arr = arr[:, :, ::-1]
    elif arr.shape[2] == 4:
        arr = arr[:, :, [2, 1, 0, 3]]
    return np.ascontiguousarray(arr)


def encode(pixels: np.ndarray, suffix: str, name: PathLike | None = None) -> bytes:
    """The bytes of an image file of format ``suffix`` (``.png``) holding ``pixels``.

    Args:
        pixels: ``(H, W[, C])`` uint8 (or uint16) in OpenCV's channel order.
        suffix: the file name's suffix; it picks the format.
        name: the file, for the message.

    Raises:
        FileError: OpenCV has no writer for ``suffix`` or cannot encode ``pixels``.
    """
    what = shown(name) if name is not None else f"a {suffix or 'suffix-less'} image"
    ext = suffix.lower()
    if not ext.startswith(".") or len(ext) < 2 or not ext.isascii() or not ext[1:].isalnum():
        raise FileError(f"cannot write {what}: no image format for the suffix {shown(suffix)!r}")
    try:
        ok, buf = cv2.imencode(ext, pixels)
    except cv2.error as exc:  # e.g. a suffix OpenCV has no writer for
        why = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), "OpenCV error")
        raise FileError(f"cannot write {what}: {why}") from None
    if not ok:
        raise FileError(f"cannot write {what}: OpenCV cannot encode it as {ext}")
    return buf.tobytes()


def write_uint8(
    path: PathLike, pixels: np.ndarray, *, overwrite: bool = True, option: str = "--overwrite"
) -> Path:
    """Write ``(H, W[, C])`` uint8 pixels in OpenCV's channel order; returns the path.

    The format follows the file name's suffix (``.png``); missing parent folders are made.
    The file is encoded in memory and written atomically (:func:`blindkit.files.write_bytes`).

    Args:
        path: the file, any name the OS takes (str or bytes).
        pixels: the image.
        overwrite: replace an existing file (the default, for writers into fresh folders);
            ``False`` refuses it, naming ``option``.
        option: the flag named in a refusal.

    Raises:
        FileError: (an ``OSError``) naming the file: it exists and ``overwrite`` is off, the
            suffix has no encoder, or the OS refused the write (its reason kept).
    """
    p = check_new(path, overwrite, option)
    data = encode(pixels, p.suffix, p)
    return write_bytes(p, data, overwrite=overwrite, option=option)


def write_png(
    path: PathLike, x: Tensor, *, overwrite: bool = True, option: str = "--overwrite"
) -> Path:
    """Write ``(C, H, W)`` float in ``[0, 1]`` (C in 1, 3, 4) as an 8-bit PNG; returns the path.

    ``overwrite`` and ``option`` are those of :func:`write_uint8`.
    """
    p = Path(os.fsdecode(path))
    if x.ndim != 3 or x.shape[0] not in (1, 3, 4):
        raise ValueError(
            f"write_png({shown(p)}): expected (C, H, W) with C in 1, 3, 4, got {tuple(x.shape)}"
        )
    return write_uint8(p, to_uint8(x), overwrite=overwrite, option=option)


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
