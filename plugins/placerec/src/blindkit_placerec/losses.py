"""A place-aware InfoNCE loss over anchor / positive descriptor pairs."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from blindkit_placerec.metrics import same_place

__all__ = ["place_info_nce"]


def place_info_nce(
    anchor: Tensor,
    positive: Tensor,
    position: Tensor,
    floor: Tensor,
    radius: float,
    temperature: float = 0.07,
) -> Tensor:
    """Symmetric InfoNCE: each anchor must pick its own positive among the batch's positives.

    Other items of the batch are negatives, except those that show the same place as the
    anchor (same floor, within ``radius`` metres): they are masked out, not pushed away.

    Args:
        anchor: ``(B, D)`` L2-normalised descriptors of the anchors.
        positive: ``(B, D)`` descriptors of their positives (the same place, another run).
        position: ``(B, 3)`` positions of the anchors.
        floor: ``(B,)`` floors of the anchors.
        radius: metres within which two frames show the same place.
        temperature: softmax temperature.

    Raises:
        ValueError: shapes disagree or the temperature is not positive.
    """
    if anchor.shape != positive.shape or anchor.ndim != 2:
        raise ValueError(
            f"anchor and positive must both be (B, D), got {tuple(anchor.shape)}, "
            f"{tuple(positive.shape)}"
        )
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    logits = anchor.float() @ positive.float().T / temperature
    near = same_place(position, position, floor, floor, radius)
    eye = torch.eye(len(anchor), dtype=torch.bool, device=anchor.device)
    logits = logits.masked_fill(near.to(anchor.device) & ~eye, float("-inf"))
    target = torch.arange(len(anchor), device=anchor.device)
    return 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.T, target))
