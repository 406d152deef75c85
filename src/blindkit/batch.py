"""The batch contract: what a datamodule hands the blinding task.

Batches are plain dicts (kornia and ``default_collate`` work on them directly), typed with
:class:`BlindBatch` so the contract is written down and checked by mypy.

Shapes use ``B`` for batch, ``C`` for image channels, ``H x W`` for the image grid. Images are
float tensors in ``[0, 1]``; masks are float tensors in ``[0, 1]`` with one channel (1 marks a
pixel of the target class). A binary mask holds only 0 and 1; a soft (feathered) one may hold
values in between.
"""

from __future__ import annotations

from typing import TypedDict

from torch import Tensor

__all__ = ["BlindBatch", "ImageBatch", "validate_blind_batch"]


class ImageBatch(TypedDict, total=False):
    """A batch of plain images, what the non-blind :class:`~blindkit.tasks.VQVAETask` reads.

    Keys:
        image: ``(B, C, H, W)`` images in ``[0, 1]``.
    """

    image: Tensor


class BlindBatch(TypedDict, total=False):
    """A batch of Siamese pairs, what :class:`~blindkit.tasks.BlindTask` reads.

    Keys:
        image: ``(B, C, H, W)`` x_c, images that do not contain the target classes.
        overlay: ``(B, C, H, W)`` x_c', the same images with objects of the classes pasted in.
        overlay_mask: ``(B, 1, H, W)`` M, where the pasted objects are (soft or binary).
        natural: ``(N, C, H, W)`` optional natural images that contain the classes (Z_c').
        natural_mask: ``(N, 1, H, W)`` their class masks; required when ``natural`` is given.
        boxes: optional per-object boxes of the overlay, ``(B, K, 4)`` as x0, y0, x1, y1 pixels,
            rows of ``-1`` for absent objects.
    """

    image: Tensor
    overlay: Tensor
    overlay_mask: Tensor
    natural: Tensor
    natural_mask: Tensor
    boxes: Tensor


def validate_blind_batch(batch: BlindBatch) -> None:
    """Check that a batch honours :class:`BlindBatch`; raise ``KeyError``/``ValueError`` if not.

    Called once on the first batch by the blinding task, so a datamodule that breaks the
    contract fails with a message naming the key instead of a shape error deep in a conv.

    Args:
        batch: the batch to check.

    Raises:
        KeyError: a required key is missing.
        ValueError: a tensor has the wrong rank or a shape that does not match ``image``.
    """
    for key in ("image", "overlay", "overlay_mask"):
        if key not in batch:
            raise KeyError(
                f"blind batch is missing key {key!r}; got keys {sorted(batch)}. "
                "A blind batch needs 'image' (x_c), 'overlay' (x_c') and 'overlay_mask' (M)."
            )
    image, overlay, mask = batch["image"], batch["overlay"], batch["overlay_mask"]
    if image.ndim != 4:
        raise ValueError(f"batch['image'] must be (B, C, H, W), got shape {tuple(image.shape)}")
    if overlay.shape != image.shape:
        raise ValueError(
            f"batch['overlay'] has shape {tuple(overlay.shape)} but batch['image'] has "
            f"{tuple(image.shape)}; x_c and x_c' must match"
        )
    b, _, h, w = image.shape
    if mask.shape != (b, 1, h, w):
        raise ValueError(
            f"batch['overlay_mask'] must be (B, 1, H, W) = {(b, 1, h, w)}, got {tuple(mask.shape)}"
        )
    if "natural" in batch:
        if "natural_mask" not in batch:
            raise KeyError("batch has 'natural' but no 'natural_mask'; natural images need masks")
        nat, nmask = batch["natural"], batch["natural_mask"]
        if nat.ndim != 4 or nat.shape[1:] != image.shape[1:]:
            raise ValueError(
                f"batch['natural'] must be (N, {image.shape[1]}, {h}, {w}), got {tuple(nat.shape)}"
            )
        if nmask.shape != (nat.shape[0], 1, h, w):
            raise ValueError(
                f"batch['natural_mask'] must be {(nat.shape[0], 1, h, w)}, got {tuple(nmask.shape)}"
            )
