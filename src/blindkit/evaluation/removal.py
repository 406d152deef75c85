"""Mask-free removal: decode images through a blind model, ``x -> D(E(x))``, no mask given.

Resolution policy (the VQ-VAE-2 needs sides divisible by 8; the output always has the
input's exact size):

* ``size=None`` (default): the image is processed at its own resolution. It is padded on the
  right and bottom by edge replication up to the next multiple of 8, decoded, and the pad is
  cropped off. No resampling: pixel ``(i, j)`` of the output is the model's reconstruction
  of pixel ``(i, j)`` of the input.
* ``size=S``: the image is resized (bilinear, antialiased) so that its longer side is ``S``
  and both sides are multiples of 8, decoded, and resized back to the input's size. Use
  the size the model was trained at when the objects in the input are much larger (in
  pixels) than the ones it learnt to be blind to.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import torch
import torch.nn.functional as F
from torch import Tensor

from blindkit.data import io as data_io
from blindkit.data.errors import DataError
from blindkit.models.vqvae2 import VQVAE2

__all__ = [
    "IMAGE_SUFFIXES",
    "RemovalError",
    "check_out_dir",
    "collect_images",
    "decode_without_mask",
    "read_image",
    "remove_objects",
    "work_size",
    "write_image",
]

#: Files a directory argument expands to (case-insensitive), as the data side reads them.
IMAGE_SUFFIXES: tuple[str, ...] = tuple(data_io.IMAGE_SUFFIXES)


class RemovalError(ValueError):
    """An input cannot be read or an output cannot be written; names the file."""


def _round8(n: float) -> int:
    return max(8, round(n / 8.0) * 8)


def work_size(height: int, width: int, size: int) -> tuple[int, int]:
    """The processing size for ``size=S``: longer side ``S``, aspect kept, multiples of 8."""
    if size < 8:
        raise ValueError(f"size must be at least 8, got {size}")
    scale = size / max(height, width)
    return _round8(height * scale), _round8(width * scale)


@torch.no_grad()
def decode_without_mask(net: VQVAE2, images: Tensor, size: int | None = None) -> Tensor:
    """``D(E(x))`` for ``(B, C, H, W)`` images of any size, at that size; see the module doc.

    Args:
        net: the (blind) network; run in eval mode, codebooks not updated.
        images: images in ``[0, 1]``.
        size: ``None`` to pad to multiples of 8, or the longer side to resize to.

    Returns:
        ``(B, C, H, W)`` reconstructions clamped to ``[0, 1]``.
    """
    net.eval()
    h, w = images.shape[-2:]
    if size is None:
        ph, pw = (-h) % 8, (-w) % 8
        x = F.pad(images, (0, pw, 0, ph), mode="replicate") if ph or pw else images
        recon, _ = net(x, update=False)
        out = recon[..., :h, :w]
    else:
        th, tw = work_size(h, w, size)
        x = images
        if (th, tw) != (h, w):
            x = F.interpolate(images, size=(th, tw), mode="bilinear", antialias=True)
        recon, _ = net(x, update=False)
        out = recon
        if (th, tw) != (h, w):
            out = F.interpolate(recon, size=(h, w), mode="bilinear", antialias=True)
    return out.float().clamp(0, 1)


def read_image(path: str | Path) -> Tensor:
    """Read an image file as ``(3, H, W)`` float RGB in ``[0, 1]`` (:mod:`blindkit.data.io`).

    Raises:
        RemovalError: the file is missing or not a readable image.
    """
    try:
        return data_io.read_image(path)
    except DataError as exc:
        raise RemovalError(f"cannot read input image: {exc}") from None


def write_image(path: str | Path, image: Tensor) -> Path:
    """Write a ``(3, H, W)`` float image in ``[0, 1]`` as an 8-bit PNG.

    Raises:
        RemovalError: the file cannot be written.
    """
    try:
        return data_io.write_png(path, image)
    except (DataError, OSError) as exc:
        raise RemovalError(f"could not write {path}: {exc}") from None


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
    """Check that ``out_dir`` is, or can be made, a folder (before any work).

    Raises:
        RemovalError: ``out_dir`` or one of its parents is a file.
    """
    out_dir = Path(out_dir)
    for parent in (out_dir, *out_dir.parents):
        if parent.exists():
            if not parent.is_dir():
                what = (
                    "is a file, not a folder"
                    if parent == out_dir
                    else f"is under the file {parent}"
                )
                raise RemovalError(f"--out {out_dir} {what}")
            return


def _output_paths(images: Sequence[Path], out_dir: Path, overwrite: bool = False) -> list[Path]:
    check_out_dir(out_dir)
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
    existing = [t for t in outs if t.exists()]
    if existing and not overwrite:
        more = f" (and {len(existing) - 1} more)" if len(existing) > 1 else ""
        raise RemovalError(
            f"{existing[0]} already exists{more}; pass --overwrite to replace it, or choose "
            "another --out"
        )
    return list(outs)


def remove_objects(
    net: VQVAE2,
    inputs: Iterable[str | Path],
    out_dir: str | Path,
    size: int | None = None,
    device: str | torch.device = "cpu",
    progress: bool = True,
    overwrite: bool = False,
) -> list[Path]:
    """Decode every input image through ``net`` without a mask; write ``out_dir/<stem>.png``.

    Args:
        net: the blind network.
        inputs: image files and/or directories of images.
        out_dir: output directory (created).
        size: resolution policy, see the module doc.
        device: where to run the network.
        progress: show a progress bar on stderr.
        overwrite: replace outputs that already exist (refused otherwise, before any work).

    Returns:
        The written files, in input order.

    Raises:
        RemovalError: an unreadable input, clashing output names, an output that exists
            (without ``overwrite``) or would replace an input, or an unwritable output.
    """
    from tqdm import tqdm

    images = collect_images(inputs)
    for p in images:  # fail before any work on a file OpenCV has no decoder for
        if not cv2.haveImageReader(str(p)):
            raise RemovalError(f"cannot read {p}: not an image file OpenCV can decode")
    out_dir = Path(out_dir)
    targets = _output_paths(images, out_dir, overwrite)
    if net.in_channels != 3:
        raise RemovalError(
            f"remove works on RGB images; the model expects {net.in_channels} channels"
        )
    net = net.to(device).eval()
    written = []
    for src, dst in tqdm(
        list(zip(images, targets, strict=True)), desc="remove", unit="img", disable=not progress
    ):
        x = read_image(src).unsqueeze(0).to(device)
        written.append(write_image(dst, decode_without_mask(net, x, size)[0]))
    return written
