"""Mask-free removal: decode images through a blind model, ``x -> D(E(x))``, no mask given.

Resolution policy (the VQ-VAE-2 needs sides divisible by 8; the output always has the
input's exact size):

* ``size=None`` (``--size native``): the image is processed at its own resolution. It is
  padded on the right and bottom by edge replication up to the next multiple of 8, decoded,
  and the pad is cropped off. No resampling: pixel ``(i, j)`` of the output is the model's
  reconstruction of pixel ``(i, j)`` of the input.
* ``size=S``: the image is resized (bilinear, antialiased) so that its longer side is ``S``
  and both sides are multiples of 8, decoded, and resized back to the input's size. ``blindkit
  remove`` uses the longer side of the size the model was trained at by default: a model is
  blind to objects of the size (in pixels) it learnt them at, and the training data is
  letterboxed the same way.

:func:`~blindkit.evaluation.removal_batch.remove_objects` runs the images in batches of one processing size
(:mod:`blindkit.evaluation.removal_batch`): DataLoader workers decode and resize, the network
runs on stacked batches (one image per call in float32, so that the files are those that
``batch_size=1`` writes), threads write the PNGs. Each image is prepared and finished on its
own. Outputs are written to a sibling temporary folder
and moved into ``out_dir`` when all are done (:class:`~blindkit.evaluation.staging.StagedFolder`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from blindkit import images as image_files
from blindkit.data import io as data_io
from blindkit.data.errors import DataError
from blindkit.errors import BlindkitError
from blindkit.files import not_writable, os_reason, shown
from blindkit.models.vqvae2 import VQVAE2

__all__ = [
    "IMAGE_SUFFIXES",
    "PRECISIONS",
    "OutputWriteError",
    "Precision",
    "RemovalError",
    "check_out_dir",
    "collect_images",
    "decode_without_mask",
    "finish",
    "plan_outputs",
    "prepare",
    "read_image",
    "run_network",
    "work_size",
    "write_image",
    "write_uint8",
]

#: Files a directory argument expands to (case-insensitive), as the data side reads them.
IMAGE_SUFFIXES: tuple[str, ...] = tuple(data_io.IMAGE_SUFFIXES)

Precision = Literal["32", "bf16"]
#: ``"32"``: float32; ``"bf16"``: the network under bfloat16 autocast (the nearest-code
#: search stays float32 inside the quantiser).
PRECISIONS: tuple[str, ...] = ("32", "bf16")


class RemovalError(BlindkitError, ValueError):
    """An input cannot be read or an output cannot be written; names the file."""


def _round8(n: float) -> int:
    return max(8, round(n / 8.0) * 8)


def work_size(height: int, width: int, size: int) -> tuple[int, int]:
    """The processing size for ``size=S``: longer side ``S``, aspect kept, multiples of 8."""
    if size < 8:
        raise ValueError(f"size must be at least 8, got {size}")
    scale = size / max(height, width)
    return _round8(height * scale), _round8(width * scale)


def prepare(images: Tensor, size: int | None = None) -> Tensor:
    """``(..., C, H, W)`` images at their processing size (see the module doc).

    ``size=None`` pads right and bottom by edge replication to multiples of 8; ``size=S``
    resizes to :func:`work_size`. Images already of that size are returned as they are.
    """
    h, w = images.shape[-2:]
    x = images if images.ndim == 4 else images.unsqueeze(0)
    if size is None:
        ph, pw = (-h) % 8, (-w) % 8
        if ph or pw:
            x = F.pad(x, (0, pw, 0, ph), mode="replicate")
    else:
        th, tw = work_size(h, w, size)
        if (th, tw) != (h, w):
            x = F.interpolate(x, size=(th, tw), mode="bilinear", antialias=True)
    return x if images.ndim == 4 else x[0]


def finish(recon: Tensor, hw: tuple[int, int], size: int | None = None) -> Tensor:
    """Back from the processing size to ``hw``: crop (``size=None``) or resize; clamped."""
    h, w = hw
    if size is None:
        out = recon[..., :h, :w]
    elif tuple(recon.shape[-2:]) != (h, w):
        x = recon if recon.ndim == 4 else recon.unsqueeze(0)
        out = F.interpolate(x, size=(h, w), mode="bilinear", antialias=True)
        out = out if recon.ndim == 4 else out[0]
    else:
        out = recon
    return out.float().clamp(0, 1)


@torch.no_grad()
def run_network(net: VQVAE2, x: Tensor, precision: str = "32") -> Tensor:
    """``D(E(x))`` of a ``(B, C, H, W)`` batch (sides multiples of 8), float32, not clamped.

    Args:
        net: the network, in eval mode; codebooks are not updated.
        x: the batch, on the network's device.
        precision: ``"32"`` or ``"bf16"`` (autocast).
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if next(net.parameters()).is_contiguous(memory_format=torch.channels_last):
        x = x.contiguous(memory_format=torch.channels_last)
    with torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=precision == "bf16"):
        recon, _ = net(x, update=False)
    return recon.float()


@torch.no_grad()
def decode_without_mask(
    net: VQVAE2, images: Tensor, size: int | None = None, precision: str = "32"
) -> Tensor:
    """``D(E(x))`` for ``(B, C, H, W)`` images of any size, at that size; see the module doc.

    Args:
        net: the (blind) network; run in eval mode, codebooks not updated.
        images: images in ``[0, 1]``.
        size: ``None`` to pad to multiples of 8, or the longer side to resize to.
        precision: ``"32"`` or ``"bf16"``.

    Returns:
        ``(B, C, H, W)`` reconstructions clamped to ``[0, 1]``.
    """
    net.eval()
    h, w = images.shape[-2:]
    return finish(run_network(net, prepare(images, size), precision), (h, w), size)


def read_image(path: str | Path) -> Tensor:
    """Read an image file as ``(3, H, W)`` float RGB in ``[0, 1]`` (:mod:`blindkit.data.io`).

    Raises:
        RemovalError: the file is missing or not a readable image.
    """
    try:
        return data_io.read_image(path)
    except DataError as exc:
        raise RemovalError(f"cannot read input image: {exc}") from None


class OutputWriteError(RemovalError):
    """One output file could not be written: its path and the OS's reason.

    The path may be in the staging folder; :func:`~blindkit.evaluation.removal_batch.remove_objects`
    names the output's final place instead.
    """

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path, self.reason = Path(path), reason
        super().__init__(f"cannot write {shown(self.path)}: {reason}")


def write_image(path: str | Path, image: Tensor) -> Path:
    """Write a ``(3, H, W)`` float image in ``[0, 1]`` as an 8-bit PNG.

    Raises:
        OutputWriteError: the file cannot be written.
    """
    try:
        return data_io.write_png(path, image)
    except (DataError, OSError) as exc:
        raise OutputWriteError(path, os_reason(exc)) from exc


def write_uint8(path: str | Path, pixels: np.ndarray) -> Path:
    """Write ``(H, W, C)`` uint8 pixels in OpenCV's channel order (``to_uint8``) as a PNG.

    Raises:
        OutputWriteError: the file cannot be written.
    """
    try:
        return image_files.write_uint8(path, pixels)
    except (cv2.error, OSError) as exc:
        raise OutputWriteError(path, os_reason(exc)) from exc


def collect_images(inputs: Iterable[str | Path]) -> list[Path]:
    """Expand the arguments: a file stays, a directory means every image file in it (sorted).

    Raises:
        RemovalError: an argument does not exist, or a directory holds no image.
    """
    out: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            found = sorted(
                f for f in p.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES
            )
            if not found:
                raise RemovalError(
                    f"directory {p} holds no image ({', '.join(IMAGE_SUFFIXES)} files)"
                )
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise RemovalError(f"input {p} does not exist")
    return out


def check_out_dir(out_dir: str | Path) -> None:
    """Check that ``out_dir`` is, or can be made, a writable folder (before any work).

    Raises:
        RemovalError: ``out_dir`` or one of its parents is a file, or the nearest existing
            folder is not writable.
    """
    import os

    out_dir = Path(out_dir)
    for parent in (out_dir, *out_dir.parents):
        if parent.exists():
            if not parent.is_dir():
                what = (
                    "is a file, not a folder"
                    if parent == out_dir
                    else f"is under the file {shown(parent)}"
                )
                raise RemovalError(f"--out {shown(out_dir)} {what}")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise RemovalError(
                    f"--out {shown(out_dir)}: the folder {shown(parent)} is not writable: "
                    f"{not_writable(parent)}"
                )
            return


def plan_outputs(
    inputs: Iterable[str | Path], out_dir: str | Path, overwrite: bool = False
) -> tuple[list[Path], list[Path]]:
    """The input images and their output files, checked before any work starts.

    Returns:
        ``(images, targets)``: ``targets[i]`` is ``out_dir/<stem of images[i]>.png``.

    Raises:
        RemovalError: a missing input, ``out_dir`` that is an input folder or cannot be a
            folder, two inputs with one output name, an output that would replace an input,
            an output that exists (without ``overwrite``), or a file OpenCV cannot decode.
    """
    inputs = list(inputs)
    out_dir = Path(out_dir)
    check_out_dir(out_dir)
    if out_dir.is_dir():
        for item in inputs:
            if Path(item).is_dir() and Path(item).resolve() == out_dir.resolve():
                raise RemovalError(
                    f"--out {out_dir} is the input folder {item}; choose another --out"
                )
    images = collect_images(inputs)
    for p in images:  # fail before any work on a file OpenCV has no decoder for
        if not data_io.is_image_file(p):  # reads the signature: any name the OS takes
            raise RemovalError(f"cannot read {shown(p)}: not an image file OpenCV can decode")
    return images, _output_paths(images, out_dir, overwrite)


def _output_paths(images: Sequence[Path], out_dir: Path, overwrite: bool = False) -> list[Path]:
    outs: dict[Path, Path] = {}
    resolved_inputs = {p.resolve() for p in images}
    for p in images:
        target = out_dir / f"{p.stem}.png"
        if target in outs:
            raise RemovalError(
                f"{p} and {outs[target]} would both be written to {target}; "
                "rename one or run them separately"
            )
        if target.resolve() in resolved_inputs:
            raise RemovalError(
                f"writing {target} would overwrite the input {p}; choose another --out"
            )
        outs[target] = p
    existing = [t for t in outs if t.exists() or t.is_symlink()]
    if existing and not overwrite:
        more = f" (and {len(existing) - 1} more)" if len(existing) > 1 else ""
        raise RemovalError(
            f"{existing[0]} already exists{more}; pass --overwrite to replace it, or choose "
            "another --out"
        )
    for t in existing:
        if t.is_dir():
            raise RemovalError(f"{t} is a folder; it cannot be replaced by an image")
    return list(outs)
