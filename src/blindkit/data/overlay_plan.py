"""Host-side planning of :class:`~blindkit.data.overlay.Overlay`'s crop-and-paste compositing.

From the drawn affine matrices alone (CPU tensors, so no device sync) this decides where each
object's crop lies in its background and which objects of one slot are warped together on
crops of one padded size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["CropGroup", "plan_crops"]


# One more crop group costs about as much as blending this many more crop pixels (a dozen
# small tensor ops against per-pixel work; measured on a 2-core CPU, see docs/benchmarks.md).
_GROUP_COST_PX = 4096


@dataclass
class CropGroup:
    """Objects of one slot warped together on crops of one size (``height`` x ``width``).

    ``ints`` holds one ``[object, image, crop y0, crop x0, slot]`` row per object (the object
    indexes the valid objects in row-major order); ``coeffs`` ``(n, 2, 3)`` maps crop pixels
    ``(u, v, 1)`` to ``grid_sample``'s normalised cut-out coordinates.
    """

    objects: list[int]
    ints: list[list[int]]
    height: int
    width: int
    coeffs: Tensor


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
    cost_px: int = _GROUP_COST_PX,
) -> list[list[CropGroup]]:
    """Plan, on the host, where each object's crop lies and which objects share a warp.

    Args:
        mats: ``(n, 2, 3)`` cut-out-to-background matrices of the valid objects (CPU).
        valid: ``(B, K)`` which slots hold an object (CPU); ``n = valid.sum()``.
        src_size: ``(h, w)`` of the cut-out canvases.
        dst_size: ``(H, W)`` of the backgrounds.
        cost_px: the cost of one more group in crop pixels.

    Returns:
        For each slot, its groups. An object's crop is the box of its warped canvas (where
        bilinear sampling can be non-zero), clipped to the image; within a group every crop
        is the group's largest box, placed over the object's box and shifted to stay inside
        the image, so a crop holds the object's whole visible support. Objects entirely off
        the image are in no group.
    """
    (ch, cw), (h, w) = src_size, dst_size
    mats = mats.double()
    corners = torch.tensor(
        [[-1.0, -1.0, 1.0], [cw, -1.0, 1.0], [-1.0, ch, 1.0], [cw, ch, 1.0]], dtype=mats.dtype
    )
    pts = mats @ corners.t()  # (n, 2, 4) destination corners of the sampling support
    lo = torch.floor(pts.amin(2) - 0.01).clamp(min=0)
    hi = (torch.floor(pts.amax(2) + 0.01) + 1).clamp(max=torch.tensor([w, h], dtype=mats.dtype))
    x0, y0 = lo.long().unbind(1)
    size = (hi - lo).clamp(min=0).long()
    slots = valid.nonzero()  # (n, 2): image, slot, in the row-major order of the objects
    info = torch.stack([x0, y0, size[:, 0], size[:, 1], slots[:, 0], slots[:, 1]], 1).tolist()
    # Inverse maps, normalised as grid_sample reads them (align_corners=True).
    a_inv = torch.linalg.inv(mats[:, :, :2])
    norm = torch.tensor([2.0 / max(cw - 1, 1), 2.0 / max(ch - 1, 1)], dtype=mats.dtype)
    lin = a_inv * norm.view(1, 2, 1)
    off = -(lin @ mats[:, :, 2:]).squeeze(2) - 1.0
    plan: list[list[CropGroup]] = [[] for _ in range(valid.shape[1])]
    by_slot: dict[int, list[int]] = {}
    for i, row in enumerate(info):
        if row[2] > 0 and row[3] > 0:
            by_slot.setdefault(row[5], []).append(i)
    for j, objs in sorted(by_slot.items()):
        objs.sort(key=lambda i: -info[i][2] * info[i][3])
        hw = [(info[i][3], info[i][2]) for i in objs]
        for s0, s1 in _partition(hw, cost_px):
            members = objs[s0:s1]
            gh = max(info[i][3] for i in members)
            gw = max(info[i][2] for i in members)
            ints = [
                [i, info[i][4], min(info[i][1], h - gh), min(info[i][0], w - gw), j]
                for i in members
            ]
            pick = torch.tensor(members)
            oxy = torch.tensor([[r[3], r[2]] for r in ints], dtype=mats.dtype)
            coeffs = torch.cat(
                [lin[pick], (off[pick] + (lin[pick] @ oxy.unsqueeze(2)).squeeze(2)).unsqueeze(2)],
                2,
            )
            plan[j].append(CropGroup(members, ints, gh, gw, coeffs))
    return plan
