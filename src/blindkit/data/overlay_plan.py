"""Host-side planning of :class:`~blindkit.data.overlay.Overlay`'s crop-and-paste compositing.

From the drawn affine matrices alone (CPU tensors, so no device sync) this decides where each
object's crop lies in its background and which objects of one slot are warped together on
crops of one padded size. The geometry it starts from lives here too: the affine matrices of
the drawn cut-outs (:func:`affine_matrices`) and the boxes of masks (:func:`mask_boxes`, also
re-exported by :mod:`blindkit.data.overlay`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = [
    "GROUP_COST_PX",
    "CropPlan",
    "affine_matrices",
    "crop_grid",
    "mask_boxes",
    "plan_crops",
]


# One more crop group costs about as much as warping and blending this many more crop pixels
# (some twenty small tensor ops against the per-pixel work; measured on a 2-core CPU at batch
# 64, 128 and 256 px: docs/benchmarks.md).
GROUP_COST_PX = 12_000


@dataclass
class CropPlan:
    """Where each object's crop lies and which objects are warped together.

    Objects are listed in group order. Attributes:
        order: ``(n,)`` index of each listed object among the valid objects (row-major).
        ints: ``(n, 6)`` int64 per object: image, slot, crop x0, crop y0, the crop origin's
            offset in a flattened ``(B, 1, H, W)`` canvas and in a ``(B, 3, H, W)`` one.
        coeffs: ``(n, 2, 3)`` float64; row ``k`` gives grid coordinate ``k`` (``grid_sample``'s
            normalised cut-out x, y) of crop pixel ``(u, v)`` as ``c0 u + c1 v + c2``.
        groups: ``(start, stop, height, width, first)`` per group: a run of the listed
            objects, all from one slot, warped on ``height x width`` crops; ``first`` when
            the slot is the first (no earlier object in these images).
    """

    order: Tensor
    ints: Tensor
    coeffs: Tensor
    groups: list[tuple[int, int, int, int, bool]]


def _partition(areas: list[tuple[int, int]], cost_px: int) -> list[tuple[int, int]]:
    """Split objects sorted by decreasing area into runs minimising the padded pixel count.

    Each run is padded to its largest height and width; each run costs ``cost_px`` more. A
    dynamic programme over at most 16 blocks of the sorted list (so it stays cheap on the host).
    """
    n = len(areas)
    step = max(1, math.ceil(n / 16))
    cuts = [*range(0, n, step), n]
    m = len(cuts) - 1
    best, prev = [0.0] + [math.inf] * m, [0] * (m + 1)
    for i in range(m):
        hh = ww = 0
        for j in range(i + 1, m + 1):
            for hk, wk in areas[cuts[j - 1] : cuts[j]]:
                hh, ww = max(hh, hk), max(ww, wk)
            c = best[i] + (cuts[j] - cuts[i]) * hh * ww + cost_px
            if c < best[j]:
                best[j], prev[j] = c, i
    runs, j = [], m
    while j > 0:
        runs.append((cuts[prev[j]], cuts[j]))
        j = prev[j]
    return runs[::-1]


def plan_crops(
    mats: Tensor,
    valid: Tensor,
    src_size: tuple[int, int],
    dst_size: tuple[int, int],
    cost_px: int = GROUP_COST_PX,
) -> CropPlan:
    """Plan, on the host, where each object's crop lies and which objects share a warp.

    An object's box is the extent of its warped cut-out canvas (where bilinear sampling can be
    non-zero), clipped to the image. Objects of one slot are sorted by box area and split into
    runs (:func:`_partition`); within a run every crop has the run's largest box size, is
    placed over the object's box and shifted to stay inside the image, so it holds the
    object's whole visible support. Objects entirely off the image are left out.

    Args:
        mats: ``(n, 2, 3)`` cut-out-to-background matrices of the valid objects (CPU).
        valid: ``(B, K)`` which slots hold an object (CPU); ``n = valid.sum()``.
        src_size: ``(h, w)`` of the cut-out canvases.
        dst_size: ``(H, W)`` of the backgrounds.
        cost_px: the cost of one more group, in crop pixels.
    """
    (ch, cw), (h, w) = src_size, dst_size
    mats = mats.double()
    corners = torch.tensor(
        [[-1.0, -1.0, 1.0], [cw, -1.0, 1.0], [-1.0, ch, 1.0], [cw, ch, 1.0]], dtype=mats.dtype
    )
    pts = mats @ corners.t()  # (n, 2, 4) destination corners of the sampling support
    lo = torch.floor(pts.amin(2) - 0.01).clamp(min=0)
    hi = torch.minimum(torch.floor(pts.amax(2) + 0.01) + 1, torch.tensor([w, h], dtype=mats.dtype))
    size = (hi - lo).clamp(min=0)
    slots = valid.nonzero()  # (n, 2): image, slot, in the row-major order of the objects
    info = torch.cat([lo, size, slots.to(mats.dtype)], 1).long().tolist()
    by_slot: dict[int, list[int]] = {}
    for i, (_, _, bw, bh, _, j) in enumerate(info):
        if bw > 0 and bh > 0:
            by_slot.setdefault(j, []).append(i)
    order: list[int] = []
    rows: list[list[int]] = []
    groups: list[tuple[int, int, int, int, bool]] = []
    for j, objs in sorted(by_slot.items()):
        objs.sort(key=lambda i: -info[i][2] * info[i][3])
        for s0, s1 in _partition([(info[i][3], info[i][2]) for i in objs], cost_px):
            members = objs[s0:s1]
            gh = max(info[i][3] for i in members)
            gw = max(info[i][2] for i in members)
            groups.append((len(order), len(order) + len(members), gh, gw, j == 0))
            for i in members:
                x0, y0 = min(info[i][0], w - gw), min(info[i][1], h - gh)
                b = info[i][4]
                rows.append([b, j, x0, y0, b * h * w + y0 * w + x0, b * 3 * h * w + y0 * w + x0])
            order.extend(members)
    pick = torch.tensor(order, dtype=torch.long)
    ints = torch.tensor(rows, dtype=torch.long).view(-1, 6)
    # Inverse maps, normalised as grid_sample reads them (align_corners=True), from crop pixels.
    m = mats[pick]
    a_inv = torch.linalg.inv(m[:, :, :2])
    lin = a_inv * torch.tensor([2.0 / max(cw - 1, 1), 2.0 / max(ch - 1, 1)]).view(1, 2, 1)
    origin = ints[:, 2:4].to(mats.dtype).unsqueeze(2)
    off = (lin @ (origin - m[:, :, 2:])).squeeze(2) - 1.0
    coeffs = torch.cat([lin, off.unsqueeze(2)], 2)
    return CropPlan(pick, ints, coeffs, groups)


def crop_grid(coeffs: Tensor, height: int, width: int) -> Tensor:
    """``(n, height, width, 2)`` ``grid_sample`` grids of crops from their ``(n, 2, 3)`` coefficients.

    ``grid[..., k] = c_k0 u + c_k1 v + c_k2`` at crop pixel ``(u, v)`` (:attr:`CropPlan.coeffs`),
    as two broadcast multiply-adds in the coefficients' dtype and device.
    """
    c = coeffs.unsqueeze(1).unsqueeze(1)  # (n, 1, 1, 2, 3)
    u = torch.arange(width, device=coeffs.device, dtype=coeffs.dtype).view(1, 1, width, 1)
    v = torch.arange(height, device=coeffs.device, dtype=coeffs.dtype).view(1, height, 1, 1)
    return torch.addcmul(torch.addcmul(c[..., 2], c[..., 1], v), c[..., 0], u)


def affine_matrices(
    scale: Tensor, angle: Tensor, center: Tensor, flip: Tensor, src_size: tuple[int, int]
) -> Tensor:
    """``(n, 2, 3)`` matrices mapping cut-out pixels to background pixels.

    Each maps the cut-out's centre to ``center``, mirrors it when ``flip``, rotates it by
    ``angle`` degrees and scales it by ``scale`` (pixels of background per pixel of cut-out).

    Args:
        scale: ``(n,)`` zoom factors.
        angle: ``(n,)`` degrees.
        center: ``(n, 2)`` destination centres (x, y).
        flip: ``(n,)`` booleans.
        src_size: ``(h, w)`` of the cut-out canvas.
    """
    h, w = src_size
    rad = angle * (math.pi / 180.0)
    cos, sin = torch.cos(rad) * scale, torch.sin(rad) * scale
    f = 1.0 - 2.0 * flip.to(scale.dtype)  # -1 mirrors x
    a = torch.stack([torch.stack([cos * f, -sin], -1), torch.stack([sin * f, cos], -1)], -2)
    c_src = torch.tensor([(w - 1) / 2.0, (h - 1) / 2.0], dtype=scale.dtype, device=scale.device)
    t = center - a @ c_src
    return torch.cat([a, t.unsqueeze(-1)], dim=-1)


def mask_boxes(masks: Tensor, threshold: float = 0.0) -> Tensor:
    """``(n, 4)`` boxes ``x0, y0, x1, y1`` (exclusive) of ``(n, 1, H, W)`` masks; ``-1`` if empty.

    Boolean masks are used as they are; others are thresholded (``> threshold``).
    """
    on = masks[:, 0] if masks.dtype == torch.bool else masks[:, 0] > threshold
    cols, rows = on.any(dim=1), on.any(dim=2)
    w, h = cols.shape[1], rows.shape[1]
    x0 = cols.float().argmax(dim=1)
    x1 = w - cols.flip(1).float().argmax(dim=1)
    y0 = rows.float().argmax(dim=1)
    y1 = h - rows.flip(1).float().argmax(dim=1)
    boxes = torch.stack([x0, y0, x1, y1], dim=1).float()
    empty = ~cols.any(dim=1)
    return torch.where(empty.unsqueeze(1), torch.full_like(boxes, -1.0), boxes)
