"""Blending warped crops into the canvases of :class:`~blindkit.data.Overlay` (crop and paste).

:func:`blend_crops` composites one group of crops, premultiplied colour and soft alpha,
into the image and the two masks in place::

    x' = premult + x (1 - a),    a' = 1 - (1 - a_prev)(1 - a),    M' = max(M_prev, on)

On a CPU it writes through one strided view per crop: a group holds one slot, so at most one
object per image, and its views never overlap, so each ``torch._foreach_*`` call updates
every crop of the group in one dispatch with no index tensors (the flat gather and scatter
cost more than the blend itself there; ``tests/benchmarks/overlay.py``). On an accelerator
it gathers and scatters the crops through flat indices, a handful of kernels instead of one
per crop view. Both paths compute the same expressions in the same order, so their outputs
are bitwise equal (``tests/data/test_overlay_crop.py`` runs both).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

__all__ = ["DevicePlan", "GroupSpec", "blend_crops", "first_last"]

#: One group of a :class:`~blindkit.data.overlay_plan.CropPlan`: first and last object,
#: crop height and width, and whether it is the first slot (the canvases still hold zeros).
GroupSpec = tuple[int, int, int, int, bool]


class DevicePlan(NamedTuple):
    """The parts of a :class:`~blindkit.data.overlay_plan.CropPlan` the blend reads."""

    ints: Tensor  # CropPlan.ints on the device
    coeffs: Tensor  # CropPlan.coeffs on the device, in the image dtype
    chan: Tensor  # (1, 3, 1, 1) channel offsets of a flattened (B, 3, H, W) canvas
    host: list[list[int]]  # CropPlan.ints[:, 4:6] as host ints: the crops' flat offsets


def first_last(rows: Tensor, cols: Tensor) -> Tensor:
    """``(n, 4)`` boxes ``x0, y0, x1, y1`` of boolean row / column profiles; ``-1`` if empty."""
    x0, y0 = cols.byte().argmax(1), rows.byte().argmax(1)
    x1 = cols.shape[1] - cols.flip(1).byte().argmax(1)
    y1 = rows.shape[1] - rows.flip(1).byte().argmax(1)
    boxes = torch.stack([x0, y0, x1, y1], 1).float()
    return torch.where(cols.any(1, keepdim=True), boxes, torch.full_like(boxes, -1.0))


def blend_crops(
    canvases: tuple[Tensor, ...],
    premult: Tensor,
    soft: Tensor,
    on: Tensor,
    plan: DevicePlan,
    group: GroupSpec,
    views: bool,
) -> None:
    """Blend one group's crops into the contiguous canvases ``(out, soft_mask, mask)``.

    Args:
        canvases: ``(B, 3, H, W)`` image and ``(B, 1, H, W)`` soft and binary masks.
        premult: ``(n, 3, h, w)`` premultiplied colour of the group's crops (written to on
            the view path).
        soft: ``(n, 1, h, w)`` their soft alpha.
        on: ``(n, 1, h, w)`` their binary mask, in the canvases' dtype.
        plan: where the crops lie.
        group: which objects and what crop size.
        views: write through strided views (the CPU path) instead of flat indices.
    """
    out, soft_c, mask_c = canvases
    s0, s1, sh, sw, first = group
    keep = 1 - soft
    if views:
        w, hw = out.shape[-1], out.shape[-1] * out.shape[-2]
        size3, size1, stride = (3, sh, sw), (1, sh, sw), (hw, w, 1)
        dst = [out.as_strided(size3, stride, o3) for _, o3 in plan.host[s0:s1]]
        dst_soft = [soft_c.as_strided(size1, stride, o1) for o1, _ in plan.host[s0:s1]]
        dst_mask = [mask_c.as_strided(size1, stride, o1) for o1, _ in plan.host[s0:s1]]
        new = list(premult.unbind(0))
        torch._foreach_addcmul_(new, dst, keep.unbind(0))  # premult + x (1 - a), as addcmul
        torch._foreach_copy_(dst, new)
        if first:  # nothing pasted here yet: the canvases hold zeros
            torch._foreach_copy_(dst_soft, soft.unbind(0))
            torch._foreach_copy_(dst_mask, on.unbind(0))
            return
        torch._foreach_neg_(dst_soft)  # 1 - (1 - prev)(1 - a), in the same order of operations
        torch._foreach_add_(dst_soft, 1.0)
        torch._foreach_mul_(dst_soft, keep.unbind(0))
        torch._foreach_neg_(dst_soft)
        torch._foreach_add_(dst_soft, 1.0)
        torch._foreach_maximum_(dst_mask, on.unbind(0))
        return
    dev, n, w = out.device, s1 - s0, out.shape[-1]
    # Flat indices of the crop pixels in the (B, 1, H, W) and (B, 3, H, W) canvases.
    pix = torch.arange(sh, device=dev).view(sh, 1) * w + torch.arange(sw, device=dev)
    idx1 = (plan.ints[s0:s1, 4].view(n, 1, 1) + pix).view(-1)
    idx3 = (plan.ints[s0:s1, 5].view(n, 1, 1, 1) + (plan.chan + pix)).view(-1)
    flat = out.view(-1)
    bg = flat.index_select(0, idx3).view(n, 3, sh, sw)
    flat.index_copy_(0, idx3, torch.addcmul(premult, bg, keep).view(-1))
    soft_flat, mask_flat = soft_c.view(-1), mask_c.view(-1)
    if first:
        soft_flat.index_copy_(0, idx1, soft.reshape(-1))
        mask_flat.index_copy_(0, idx1, on.view(-1))
        return
    prev = soft_flat.index_select(0, idx1).view_as(soft)
    soft_flat.index_copy_(0, idx1, (1 - (1 - prev) * keep).view(-1))
    prev = mask_flat.index_select(0, idx1).view_as(on)
    mask_flat.index_copy_(0, idx1, torch.maximum(prev, on).view(-1))
