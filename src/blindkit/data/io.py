"""Image files to tensors (OpenCV; no PIL needed).

Mask files are read by :mod:`blindkit.data.masks`, on top of :func:`decode_raw`. Writing
(:func:`write_png`, :func:`to_uint8`) lives in :mod:`blindkit.images`; the names stay here too.

Every reader returns float tensors in ``[0, 1]``: images ``(3, H, W)`` RGB.
Grayscale images are repeated to three channels, RGBA images are split into RGB and alpha,
8- and 16-bit files are both scaled by their own maximum value.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import Tensor

from blindkit.data.errors import BadImageError
from blindkit.images import to_uint8, write_png

__all__ = ["IMAGE_SUFFIXES", "decode_raw", "read_image", "read_rgba", "to_uint8", "write_png"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def decode_raw(path: str | os.PathLike[str], error: type[Exception]) -> np.ndarray:
    """The file's pixels as OpenCV decodes them (any dtype), or ``error`` naming the file."""
    p = Path(path)
    if not p.is_file():
        raise error(f"{p}: file not found")
    try:
        data = np.fromfile(p, dtype=np.uint8)
    except OSError as exc:
        raise error(f"{p}: cannot read ({exc})") from exc
    try:
        arr = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    except cv2.error as exc:  # e.g. a header claiming more pixels than OpenCV allows
        text = str(exc)
        if "CV_IO_MAX_IMAGE_PIXELS" in text:
            why = "its header claims more pixels than OpenCV decodes (CV_IO_MAX_IMAGE_PIXELS)"
        else:
            why = next((ln.strip() for ln in text.splitlines() if ln.strip()), "OpenCV error")
        raise error(f"{p}: cannot decode: {why}") from None
    if arr is None:
        raise error(f"{p}: not a readable image (corrupt or unsupported format)")
    return arr


def _to_unit(arr: np.ndarray, path: str | os.PathLike[str], error: type[Exception]) -> np.ndarray:
    if arr.dtype == np.uint8:
        return arr.astype(np.float32) / 255.0
    if arr.dtype == np.uint16:
        return arr.astype(np.float32) / 65535.0
    if arr.dtype in (np.float32, np.float64):
        return np.clip(arr.astype(np.float32), 0.0, 1.0)
    raise error(f"{Path(path)}: unsupported pixel type {arr.dtype}")


def _decode(path: str | os.PathLike[str], error: type[Exception]) -> np.ndarray:
    return _to_unit(decode_raw(path, error), path, error)


def _channels(
    arr: np.ndarray, path: str | os.PathLike[str]
) -> tuple[np.ndarray, np.ndarray | None]:
    """Split a decoded array into ``(H, W, 3)`` RGB and an optional ``(H, W)`` alpha."""
    if arr.ndim == 2:
        return np.repeat(arr[:, :, None], 3, axis=2), None
    c = arr.shape[2]
    if c == 1:
        return np.repeat(arr, 3, axis=2), None
    if c == 2:  # gray + alpha
        return np.repeat(arr[:, :, :1], 3, axis=2), arr[:, :, 1]
    if c == 3:
        return arr[:, :, ::-1], None
    if c == 4:
        return arr[:, :, 2::-1], arr[:, :, 3]
    raise BadImageError(f"{path}: unsupported channel count {c}")


def _chw(arr: np.ndarray) -> Tensor:
    return torch.from_numpy(np.ascontiguousarray(arr.transpose(2, 0, 1)))


def read_image(path: str | os.PathLike[str]) -> Tensor:
    """Read an image as ``(3, H, W)`` RGB float in ``[0, 1]`` (alpha, if any, is dropped).

    Raises:
        BadImageError: the file is missing, corrupt, or of an unsupported layout.
    """
    rgb, _ = _channels(_decode(path, BadImageError), path)
    return _chw(rgb)


def read_rgba(path: str | os.PathLike[str]) -> tuple[Tensor, Tensor | None]:
    """Read a cut-out: ``(3, H, W)`` RGB and ``(1, H, W)`` alpha, ``None`` when it has none.

    Raises:
        BadImageError: the file is missing, corrupt, or of an unsupported layout.
    """
    rgb, alpha = _channels(_decode(path, BadImageError), path)
    a = None if alpha is None else torch.from_numpy(np.ascontiguousarray(alpha))[None]
    return _chw(rgb), a
