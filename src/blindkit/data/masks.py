"""Mask files: every encoding blindkit reads, as binary masks or as instance labels.

A mask file is decoded by :func:`read_mask_labels` into an ``(H, W)`` label image: ``0`` is
background, ``1..K`` are the instances it holds. :func:`read_mask` is the union of those
instances (what a class mask is). ``encoding="auto"`` (the default everywhere) applies these
rules in order, and refuses what fits none of them with a :class:`MaskError` naming the file and
the values it found, so that no object silently disappears:

1. **alpha**: a grey+alpha or RGBA file whose alpha varies is read from its alpha channel
   (a cut-out used as a mask); a constant alpha is dropped.
2. **colour** (channels differ, e.g. a palette PNG, which OpenCV expands to colours): each
   distinct non-black colour is one instance (a VOC ``SegmentationObject`` image, or one colour
   per file). More than :data:`MAX_LABELS` colours is refused (a photograph, not a mask).
3. **one value**: a grey mask with one non-zero value (0/1, 0/255, 0/65535, 0/7, ...) is binary.
4. **soft or 0/255**: a grey mask whose largest value is above half of its type's full scale
   (128 of 255, 32768 of 65535, 0.5 of 1.0) is thresholded at ``threshold`` of full scale:
   anti-aliased edges and 0/128/255 trimaps read as one object.
5. **instance ids**: an integer grey mask whose values all lie below half scale, with at most
   :data:`MAX_LABELS` distinct values, is a label image: each value is one instance (a
   ``pycocotools`` instance map, a 16-bit panoptic id image).

Anything else (a float mask below half scale with several values, a low-contrast soft mask with
more distinct values than an id image holds) is refused: pass ``encoding`` explicitly
(``"binary"``: any non-zero pixel is on; ``"soft"``: thresholded; ``"labels"``: each value or
colour is one instance).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch
from torch import Tensor

from blindkit.data.errors import MaskError
from blindkit.data.io import PathArg, decode_raw
from blindkit.files import shown

__all__ = ["MAX_LABELS", "MaskEncoding", "read_mask", "read_mask_labels"]

MaskEncoding = Literal["auto", "binary", "soft", "labels"]
"""How a mask file's values are read (see the module's rules for ``"auto"``)."""

MAX_LABELS = 256
"""Most instances (distinct values or colours) one mask file may hold."""

_ENCODINGS = ("auto", "binary", "soft", "labels")


def _full_scale(arr: np.ndarray) -> float:
    if arr.dtype == np.uint8:
        return 255.0
    if arr.dtype == np.uint16:
        return 65535.0
    return 1.0


def _values(arr: np.ndarray) -> str:
    """The distinct values of ``arr`` for a message: a few, then a count."""
    u = np.unique(arr)
    shown = ", ".join(f"{v:g}" for v in u[:6].tolist())
    return f"{len(u)} distinct values ({shown}{', ...' if len(u) > 6 else ''})"


def _drop_alpha(arr: np.ndarray) -> np.ndarray:
    """Rule 1: a varying alpha is the mask; a constant one is dropped."""
    if arr.ndim == 3 and arr.shape[2] in (2, 4):
        alpha = arr[:, :, -1]
        if alpha.size and alpha.min() != alpha.max():
            return alpha
        arr = arr[:, :, :-1]
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    return arr


def _colour_labels(arr: np.ndarray, path: str) -> np.ndarray:
    """Each distinct non-black colour of ``(H, W, 3)`` is one label, in order of colour value."""
    a = arr.astype(np.int64)
    key = (a[:, :, 0] << 42) | (a[:, :, 1] << 21) | a[:, :, 2]
    colours, inverse = np.unique(key, return_inverse=True)
    labels = inverse.reshape(key.shape).astype(np.int32)
    if colours[0] != 0:  # no black pixel: every colour is an instance
        labels += 1
    if len(colours) - int(colours[0] == 0) > MAX_LABELS:
        raise MaskError(
            f"{path}: colour mask with {len(colours)} colours (more than {MAX_LABELS}): not a "
            "mask (a photograph?); masks are 0/255, 0/1, 16-bit, soft, palette or instance ids"
        )
    return labels


def _grey_labels(arr: np.ndarray, path: str, threshold: float) -> np.ndarray:
    """Rules 3-5 for a single-channel mask."""
    full = _full_scale(arr)
    nonzero = arr[arr > 0]
    if nonzero.size == 0:
        return np.zeros(arr.shape, np.int32)
    top = float(nonzero.max())
    if float(nonzero.min()) == top:  # rule 3: one value
        return (arr > 0).astype(np.int32)
    if top > full / 2:  # rule 4: soft / 0-255
        return (arr > threshold * full).astype(np.int32)
    if arr.dtype.kind in "ui":  # rule 5: instance ids
        ids, inverse = np.unique(arr, return_inverse=True)
        if len(ids) - 1 <= MAX_LABELS:
            return inverse.reshape(arr.shape).astype(np.int32)
    raise MaskError(
        f"{path}: cannot tell how to read this mask: {_values(arr)}, all below half scale "
        f"({full:g}); not 0/1, 0/255, 16-bit, soft (peak above half scale) or instance ids "
        f"(at most {MAX_LABELS}); set the source's mask encoding ('binary', 'soft', 'labels')"
    )


def _explicit(arr: np.ndarray, path: str, encoding: str, threshold: float) -> np.ndarray:
    if encoding == "binary":
        grey = arr if arr.ndim == 2 else arr.max(axis=2)
        return np.asarray(grey > 0, dtype=np.int32)
    if encoding == "soft":
        grey = arr if arr.ndim == 2 else arr.max(axis=2)
        labels = (grey > threshold * _full_scale(arr)).astype(np.int32)
        if not labels.any() and (grey > 0).any():
            raise MaskError(
                f"{path}: soft mask has non-zero pixels (peak {float(grey.max()) / _full_scale(arr):.3g} "
                f"of full scale) but none above the threshold {threshold:g}: the object would vanish"
            )
        return labels
    if arr.ndim == 3:
        return _colour_labels(arr, path)
    ids, inverse = np.unique(arr, return_inverse=True)
    if len(ids) - int(ids[0] == 0) > MAX_LABELS:
        raise MaskError(f"{path}: label mask with {len(ids)} values (more than {MAX_LABELS})")
    labels = inverse.reshape(arr.shape).astype(np.int32)
    if ids[0] != 0:  # no background value: every value is an instance
        labels += 1
    return labels


def labels_from_array(
    arr: np.ndarray,
    path: PathArg,
    encoding: MaskEncoding = "auto",
    threshold: float = 0.5,
) -> np.ndarray:
    """Decode a mask's pixels (as OpenCV gives them: BGR, any dtype) into ``(H, W)`` int32 labels.

    Args:
        arr: ``(H, W)`` or ``(H, W, C)`` pixels.
        path: the file, for messages (any name the OS takes; shown escaped).
        encoding: ``"auto"`` (the module's rules), ``"binary"``, ``"soft"`` or ``"labels"``.
        threshold: fraction of full scale above which a soft mask is on.

    Raises:
        MaskError: the values fit no rule (naming the file and the values found).
    """
    p = shown(path)
    if encoding not in _ENCODINGS:
        raise MaskError(
            f"{p}: mask encoding must be one of {', '.join(_ENCODINGS)}, got {encoding!r}"
        )
    if arr.dtype not in (np.uint8, np.uint16, np.float32, np.float64):
        raise MaskError(f"{p}: unsupported mask pixel type {arr.dtype}")
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise MaskError(f"{p}: holds NaN or infinite pixels")
    if arr.ndim == 3 and arr.shape[2] not in (1, 2, 3, 4):
        raise MaskError(f"{p}: unsupported mask channel count {arr.shape[2]}")
    arr = _drop_alpha(arr)
    if encoding != "auto":
        return _explicit(arr, p, encoding, threshold)
    if arr.ndim == 3:
        if (arr == arr[:, :, :1]).all():  # grey stored as colour
            arr = arr[:, :, 0]
        else:
            return _colour_labels(arr, p)
    return _grey_labels(arr, p, threshold)


def read_mask_labels(
    path: PathArg, encoding: MaskEncoding = "auto", threshold: float = 0.5
) -> Tensor:
    """Read a mask file as ``(H, W)`` int64 instance labels (0 = background).

    Raises:
        MaskError: the file is missing, corrupt, or its values fit no encoding rule.
    """
    arr = decode_raw(path, MaskError)
    return torch.from_numpy(labels_from_array(arr, path, encoding, threshold).astype(np.int64))


def read_mask(path: PathArg, threshold: float = 0.5, encoding: MaskEncoding = "auto") -> Tensor:
    """Read a mask file as binary ``(1, H, W)`` float: the union of its instances.

    Raises:
        MaskError: the file is missing, corrupt, or its values fit no encoding rule.
    """
    return (read_mask_labels(path, encoding, threshold) > 0).to(torch.float32)[None]
