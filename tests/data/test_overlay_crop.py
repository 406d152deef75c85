"""Crop-and-paste compositing equals warping and blending whole canvases (issue 11, item 1).

``_whole_canvas`` is the previous implementation of :meth:`Overlay.forward` (one
``kornia.geometry.transform.warp_affine`` over whole canvases, slot-by-slot blending of whole
canvases), kept here as the reference. Both draw the same parameters from equal generators.
"""

from __future__ import annotations

import math

import pytest
import torch
from kornia.filters import gaussian_blur2d
from kornia.geometry.transform import warp_affine

from blindkit.data.overlay import Overlay, OverlayOutput, affine_matrices, mask_boxes
from blindkit.data.overlay_plan import plan_crops

TOL = 1.0 / 255.0


def _whole_canvas(
    ov: Overlay, image: torch.Tensor, rgb: torch.Tensor, alpha: torch.Tensor, seed: int
):
    b, _, h, w = image.shape
    n, _, ch, cw = rgb.shape
    p = ov.sample(b, n, (h, w), torch.Generator().manual_seed(seed))
    valid = p.index >= 0
    sel = p.index[valid]
    scale_rgb, scale_alpha = (255.0 if t.dtype == torch.uint8 else 1.0 for t in (rgb, alpha))
    rgb, alpha = rgb[sel].to(image.dtype) / scale_rgb, alpha[sel].to(image.dtype) / scale_alpha
    if any(v > 0 for v in ov.jitter) and rgb.shape[0]:
        rgb = ov._colour(rgb, alpha, p.jitter[valid])
    zoom = p.scale[valid] * (min(h, w) / max(ch, cw))
    mats = affine_matrices(zoom, p.angle[valid], p.center[valid], p.flip[valid], (ch, cw))
    warped = warp_affine(
        torch.cat([rgb * alpha, alpha], 1),
        mats,
        dsize=(h, w),
        mode="bilinear",
        padding_mode="zeros",
        align_corners=True,
    )
    premult, a = warped[:, :3], warped[:, 3:]
    on = a > ov.binary_threshold
    soft = a
    if ov.feather > 0:
        ks = 2 * math.ceil(3 * ov.feather) + 1
        soft = torch.minimum(a, gaussian_blur2d(a, (ks, ks), (ov.feather, ov.feather), "constant"))
    if ov.binary_threshold > 0:
        soft = soft * on
    if soft is not a:
        premult = premult * (soft / a.clamp_min(1e-6))
    out, keep, mask = image.clone(), torch.ones_like(image[:, :1]), torch.zeros_like(image[:, :1])
    pos = torch.cumsum(valid.reshape(-1), 0).reshape(valid.shape) - 1
    for j in range(valid.shape[1]):
        rows = valid[:, j].nonzero().squeeze(1)
        src = pos[rows, j]
        out[rows] = torch.addcmul(premult[src], out[rows], 1 - soft[src])
        keep[rows] = keep[rows] * (1 - soft[src])
        mask[rows] = torch.maximum(mask[rows], on[src].to(image.dtype))
    boxes = torch.full((b, ov.k_max, 4), -1.0)
    if sel.numel():
        boxes[valid] = mask_boxes(on)
    return out, 1 - keep, mask, boxes


def _ellipse_bank(
    n: int = 12, s: int = 24, soft: bool = False
) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    yy, xx = torch.meshgrid(torch.linspace(-1, 1, s), torch.linspace(-1, 1, s), indexing="ij")
    r = torch.rand(n, 1, 1, generator=g) * 0.5 + 0.5
    d = xx**2 / r**2 + yy**2
    mask = ((1 - d).clamp(0, 1) * 2).clamp(max=1) if soft else (d <= 1).float()
    rgb = torch.rand(n, 3, s, s, generator=g)  # textured, so warping errors show
    return rgb, mask.unsqueeze(1)


def _compare(ov: Overlay, image: torch.Tensor, rgb: torch.Tensor, mask: torch.Tensor, seed: int):
    ref_out, ref_soft, ref_mask, ref_boxes = _whole_canvas(ov, image, rgb, mask, seed)
    got: OverlayOutput = ov(image, rgb, mask, generator=torch.Generator().manual_seed(seed))
    assert (got.overlay - ref_out).abs().max() <= TOL
    assert (got.soft_mask - ref_soft).abs().max() <= TOL
    # The binary mask may differ only where the weight is below 1/255 in both (edge pixels
    # whose bilinear weight is a rounding error away from zero).
    differ = got.mask != ref_mask
    assert not (differ & ((got.soft_mask > TOL) | (ref_soft > TOL))).any()
    assert differ.float().mean() < 1e-3
    assert (got.boxes - ref_boxes).abs().max() <= 1
    assert torch.equal(got.boxes < 0, ref_boxes < 0)
    return got


@pytest.fixture(params=["views", "scatter"])
def blend(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Run a test through both blend paths; the accelerators' scatter is forced on the CPU."""
    if request.param == "scatter":
        monkeypatch.setattr(Overlay, "_cpu_views", False)
    return str(request.param)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_border_rotated_flipped_overlapping(seed: int, blend: str) -> None:
    # translate 1.0 puts centres anywhere (objects cut by every border), large objects and
    # up to four per image overlap, half of them mirrored, rotated up to 40 degrees.
    ov = Overlay(k_min=0, k_max=4, scale=(0.3, 0.9), rotation=40.0, translate=1.0, flip=0.5)
    image = torch.rand(9, 3, 40, 56, generator=torch.Generator().manual_seed(seed))
    got = _compare(ov, image, *_ellipse_bank(), seed)
    cut = (got.boxes[..., 0] == 0) | (got.boxes[..., 2] == 56) | (got.boxes[..., 1] == 0)
    assert cut.any() and got.params.flip.any() and (got.params.index[:, 1:] >= 0).any()


@pytest.mark.parametrize("seed", [3, 4])
def test_soft_masks_feather_jitter_threshold(seed: int, blend: str) -> None:
    ov = Overlay(
        k_min=1,
        k_max=3,
        scale=(0.2, 0.8),
        rotation=25.0,
        translate=1.0,
        feather=1.5,
        brightness=0.3,
        contrast=0.3,
        saturation=0.3,
        hue=0.1,
        binary_threshold=0.2,
    )
    image = torch.rand(7, 3, 48, 48, generator=torch.Generator().manual_seed(seed))
    got = _compare(ov, image, *_ellipse_bank(soft=True), seed)
    assert ((got.soft_mask > 0.05) & (got.soft_mask < 0.95)).any()


def test_uint8_bank_one_object_each_and_objects_off_the_image() -> None:
    rgb, mask = _ellipse_bank(s=32)
    rgb8, mask8 = (rgb * 255).round().to(torch.uint8), (mask * 255).to(torch.uint8)
    ov = Overlay(k_min=1, k_max=1, scale=(0.1, 0.7), rotation=15.0, translate=1.0)
    _compare(
        ov, torch.rand(16, 3, 64, 64, generator=torch.Generator().manual_seed(0)), rgb8, mask8, 5
    )
    # a tiny object centred on the corner pixel is partly off the image: still boxed right
    ov = Overlay(k_min=1, k_max=1, scale=(0.05, 0.05), rotation=0.0, translate=1.0)
    _compare(
        ov, torch.rand(12, 3, 32, 32, generator=torch.Generator().manual_seed(1)), rgb, mask, 6
    )


def test_view_and_scatter_blends_are_bitwise_equal(monkeypatch: pytest.MonkeyPatch) -> None:
    # Seeded trainings read these outputs: a 1-ulp difference between the paths moves them.
    ov = Overlay(k_min=1, k_max=4, scale=(0.3, 0.9), rotation=40.0, translate=1.0, feather=1.0)
    rgb, mask = _ellipse_bank(soft=True)
    image = torch.rand(10, 3, 40, 56, generator=torch.Generator().manual_seed(9))
    views = ov(image, rgb, mask, generator=torch.Generator().manual_seed(10))
    monkeypatch.setattr(Overlay, "_cpu_views", False)
    scatter = ov(image, rgb, mask, generator=torch.Generator().manual_seed(10))
    assert (views.params.index[:, 1:] >= 0).any()  # later slots blend over earlier ones
    for name in ("overlay", "soft_mask", "mask", "boxes"):
        assert torch.equal(getattr(views, name), getattr(scatter, name)), name


def test_strided_and_channels_last_images_composite_like_contiguous_ones() -> None:
    # The CPU path writes through strided views of a contiguous copy: the input's own layout
    # (channels-last, a slice of a larger batch) must not leak into where it writes.
    ov = Overlay(k_min=1, k_max=3, scale=(0.3, 0.9), rotation=30.0, translate=1.0)
    rgb, mask = _ellipse_bank()
    big = torch.rand(12, 3, 40, 56, generator=torch.Generator().manual_seed(7))
    image = big[::2]
    ref = ov(image.contiguous(), rgb, mask, generator=torch.Generator().manual_seed(8))
    for variant in (image, image.contiguous(memory_format=torch.channels_last)):
        got = ov(variant, rgb, mask, generator=torch.Generator().manual_seed(8))
        assert torch.equal(got.overlay, ref.overlay) and torch.equal(got.mask, ref.mask)
        assert torch.equal(got.soft_mask, ref.soft_mask)
    assert torch.equal(big[::2], image)  # the input is never written


def test_plan_keeps_every_support_inside_its_crop() -> None:
    ov = Overlay(k_min=1, k_max=3, scale=(0.1, 1.0), rotation=45.0, translate=1.0)
    p = ov.sample(20, 5, (40, 48), torch.Generator().manual_seed(2))
    valid = p.index >= 0
    zoom = p.scale[valid].double() * (40 / 16)
    mats = affine_matrices(
        zoom, p.angle[valid].double(), p.center[valid].double(), p.flip[valid], (16, 16)
    )
    plan = plan_crops(mats, valid, (16, 16), (40, 48), cost_px=64)
    warped = warp_affine(
        torch.ones(len(mats), 1, 16, 16), mats.float(), (40, 48), align_corners=True
    )
    seen = []
    for s0, s1, gh, gw, first in plan.groups:
        for i, (b, slot, x0, y0, off1, off3) in zip(
            plan.order[s0:s1].tolist(), plan.ints[s0:s1].tolist(), strict=True
        ):
            assert first == (slot == 0) and valid[b, slot]
            assert 0 <= y0 <= 40 - gh and 0 <= x0 <= 48 - gw
            assert off1 == b * 40 * 48 + y0 * 48 + x0 and off3 == b * 3 * 40 * 48 + y0 * 48 + x0
            outside = warped[i, 0].clone()
            outside[y0 : y0 + gh, x0 : x0 + gw] = 0
            assert outside.max() < 1e-4  # nothing of the object lies outside its crop
            seen.append(i)
        assert len({slot for _, slot, *_ in plan.ints[s0:s1].tolist()}) == 1  # one slot a group
    assert len(set(seen)) == len(seen) == int((warped.amax((1, 2, 3)) > 1e-4).sum())
    assert len(plan.groups) > 3  # a low group cost splits slots by size
