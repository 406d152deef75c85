"""Image files to tensors (OpenCV; no PIL needed), read through :mod:`blindkit.files`.

The room where image files become pixels. A file is read as bytes by Python (any name the OS
takes, str or bytes) and decoded from memory by ``cv2.imdecode``: OpenCV is never handed a
path. Before decoding, the size the header claims (:mod:`blindkit.data.image_header`) is
checked against :data:`MAX_IMAGE_PIXELS`, so a decompression bomb is refused before anything
is allocated. Float images holding NaN or infinity are refused, never clipped to black.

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

from blindkit.data.errors import BadImageError, ImageLimitError
from blindkit.data.image_header import HeaderError, image_format, read_header
from blindkit.files import FileError, read_bytes, shown
from blindkit.images import to_uint8, write_png

__all__ = [
    "IMAGE_SUFFIXES",
    "MAX_IMAGE_PIXELS",
    "MAX_PIXELS_VARIABLE",
    "PathArg",
    "decode_raw",
    "is_image_file",
    "max_image_pixels",
    "read_image",
    "read_rgba",
    "to_uint8",
    "write_png",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")

MAX_IMAGE_PIXELS = 89_478_485
"""Most pixels (width x height) an image file may claim; Pillow's default ``MAX_IMAGE_PIXELS``.

About 9459 x 9459; an RGB float copy of such an image takes about 1 GB. Set this attribute, or
the environment variable :data:`MAX_PIXELS_VARIABLE`, to raise or lower it (read at each call).
"""

MAX_PIXELS_VARIABLE = "BLINDKIT_MAX_IMAGE_PIXELS"
"""The environment variable that, when set, replaces :data:`MAX_IMAGE_PIXELS`."""

PathArg = str | bytes | os.PathLike[str] | os.PathLike[bytes]
"""Any name the OS takes: str (surrogate-escaped where not UTF-8), bytes, or a path object."""


def max_image_pixels() -> int:
    """The pixel limit now: ``$BLINDKIT_MAX_IMAGE_PIXELS`` if set, else :data:`MAX_IMAGE_PIXELS`.

    Raises:
        ImageLimitError: the variable is not a whole number above 0.
    """
    raw = os.environ.get(MAX_PIXELS_VARIABLE)
    if raw is None or not raw.strip():
        return int(MAX_IMAGE_PIXELS)
    try:
        value = int(raw.strip())
    except ValueError:
        value = 0
    if value <= 0:
        raise ImageLimitError(
            f"{MAX_PIXELS_VARIABLE}={shown(raw)!r}: not a whole number of pixels above 0 "
            f"(the default is {MAX_IMAGE_PIXELS})"
        )
    return value


def is_image_file(path: PathArg) -> bool:
    """Whether ``path`` starts with the signature of a format OpenCV decodes (nothing decoded).

    Takes any name the OS takes; use it instead of ``cv2.haveImageReader``, which is handed a
    path and crashes on a name that is not UTF-8. A missing or unreadable file is ``False``.
    """
    try:
        with open(os.fsdecode(path), "rb") as fh:
            head = fh.read(32)
    except OSError:
        return False
    return image_format(head) is not None


def _check_size(data: bytes, name: str, error: type[Exception]) -> None:
    """Refuse a header that claims more than :func:`max_image_pixels` (or is cut short)."""
    try:
        header = read_header(data)
    except HeaderError:
        raise error(f"{name}: not a readable image (corrupt or unsupported format)") from None
    if header is None:  # a format read by OpenCV only: its own limit applies
        return
    limit = max_image_pixels()
    if header.pixels > limit:
        raise error(
            f"{name}: header claims more pixels than blindkit decodes: {header.width}x"
            f"{header.height} px ({header.pixels:,}) is over the limit of {limit:,} pixels "
            f"(blindkit.data.io.MAX_IMAGE_PIXELS, or {MAX_PIXELS_VARIABLE}=N to raise it)"
        )


def decode_raw(path: PathArg, error: type[Exception]) -> np.ndarray:
    """The file's pixels as OpenCV decodes them (any dtype), or ``error`` naming the file.

    Args:
        path: the image file, any name the OS takes (str, surrogate-escaped str or bytes).
        error: the exception type raised for a missing, unreadable or refused file.

    Raises:
        ImageLimitError: ``$BLINDKIT_MAX_IMAGE_PIXELS`` is set to something that is not a
            whole number above 0.
    """
    p = Path(os.fsdecode(path))
    name = shown(p)
    if not p.is_file():
        raise error(f"{name}: " + ("not a regular file" if p.exists() else "file not found"))
    try:
        raw = read_bytes(p, "image")
    except FileError as exc:
        raise error(str(exc)) from exc
    _check_size(raw, name, error)
    data = np.frombuffer(raw, dtype=np.uint8)
    try:
        arr = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    except cv2.error as exc:  # e.g. a header claiming more pixels than OpenCV allows
        text = str(exc)
        if "CV_IO_MAX_IMAGE_PIXELS" in text:
            why = "its header claims more pixels than OpenCV decodes (CV_IO_MAX_IMAGE_PIXELS)"
        else:
            why = next((ln.strip() for ln in text.splitlines() if ln.strip()), "OpenCV error")
        raise error(f"{name}: cannot decode: {why}") from None
    if arr is None:
        raise error(f"{name}: not a readable image (corrupt or unsupported format)")
    return arr


def _to_unit(arr: np.ndarray, path: PathArg, error: type[Exception]) -> np.ndarray:
    if arr.dtype == np.uint8:
        return arr.astype(np.float32) / 255.0
    if arr.dtype == np.uint16:
        return arr.astype(np.float32) / 65535.0
    if arr.dtype in (np.float32, np.float64):
        if not np.isfinite(arr).all():
            raise error(f"{shown(path)}: holds NaN or infinite pixels")
        return np.clip(arr.astype(np.float32), 0.0, 1.0)
    raise error(f"{shown(path)}: unsupported pixel type {arr.dtype}")


def _decode(path: PathArg, error: type[Exception]) -> np.ndarray:
    return _to_unit(decode_raw(path, error), path, error)


def _channels(arr: np.ndarray, path: PathArg) -> tuple[np.ndarray, np.ndarray | None]:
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
    raise BadImageError(f"{shown(path)}: unsupported channel count {c}")


def _chw(arr: np.ndarray) -> Tensor:
    return torch.from_numpy(np.ascontiguousarray(arr.transpose(2, 0, 1)))


def read_image(path: PathArg) -> Tensor:
    """Read an image as ``(3, H, W)`` RGB float in ``[0, 1]`` (alpha, if any, is dropped).

    Raises:
        BadImageError: the file is missing, corrupt, over :func:`max_image_pixels`, holds
            NaN or infinite pixels, or is of an unsupported layout.
    """
    rgb, _ = _channels(_decode(path, BadImageError), path)
    return _chw(rgb)


def read_rgba(path: PathArg) -> tuple[Tensor, Tensor | None]:
    """Read a cut-out: ``(3, H, W)`` RGB and ``(1, H, W)`` alpha, ``None`` when it has none.

    Raises:
        BadImageError: the file is missing, corrupt, over :func:`max_image_pixels`, holds
            NaN or infinite pixels, or is of an unsupported layout.
    """
    rgb, alpha = _channels(_decode(path, BadImageError), path)
    a = None if alpha is None else torch.from_numpy(np.ascontiguousarray(alpha))[None]
    return _chw(rgb), a
