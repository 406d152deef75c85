from __future__ import annotations

import math

import pytest
import torch

from blindkit.data.overlay import Overlay, affine_matrices, mask_boxes


def _bank(n: int = 4, s: int = 16, colour=(1.0, 0.0, 0.0)) -> tuple[torch.Tensor, torch.Tensor]:
    rgb = torch.tensor(colour).view(1, 3, 1, 1).expand(n, 3, s, s).clone()
    mask = torch.ones(n, 1, s, s)
    return rgb, mask


def _bg(b: int = 6, h: int = 40, w: int = 48) -> torch.Tensor:
    g = torch.Generator().manual_seed(5)
    return torch.rand(b, 3, h, w, generator=g) * 0.5  # never pure red


def test_shapes_and_untouched_outside_mask() -> None:
    ov = Overlay(k_min=0, k_max=3, seed=0, feather=1.0, brightness=0.3, hue=0.1)
    x = _bg()
    out = ov(x, *_bank())
    assert out.overlay.shape == x.shape and out.mask.shape == (6, 1, 40, 48)
    assert out.soft_mask.shape == (6, 1, 40, 48) and out.boxes.shape == (6, 3, 4)
    assert set(out.mask.unique().tolist()) <= {0.0, 1.0}
    outside = (out.mask == 0).expand_as(x)
    assert torch.equal(out.overlay[outside], x[outside])  # x_c' = x_c exactly where M = 0
    assert (out.soft_mask <= out.mask).all() and ((out.soft_mask > 0) == (out.mask > 0)).all()


def test_compositing_formula_single_object() -> None:
    ov = Overlay(k_min=1, k_max=1, seed=1, rotation=30.0)
    x = _bg()
    out = ov(x, *_bank())
    s = out.soft_mask
    red = torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1)
    expected = x * (1 - s) + red * s
    assert torch.allclose(out.overlay, expected, atol=1e-5)
    assert (s == 1).any() and ((s > 0) & (s < 1)).any()  # opaque inside, anti-aliased edges


def test_k_range_and_boxes() -> None:
    ov = Overlay(k_min=1, k_max=3, seed=2, translate=0.5)
    out = ov(_bg(32), *_bank())
    valid = out.params.index >= 0
    per_bg = valid.sum(1)
    assert per_bg.min() >= 1 and per_bg.max() <= 3 and len(set(per_bg.tolist())) > 1
    assert torch.equal(out.boxes[..., 0] >= 0, valid)  # -1 rows exactly for empty slots
    # every mask pixel lies inside the union of the boxes of its image
    for b in range(4):
        union = torch.zeros(40, 48, dtype=torch.bool)
        for x0, y0, x1, y1 in out.boxes[b][valid[b]].long().tolist():
            union[y0:y1, x0:x1] = True
        assert not (out.mask[b, 0].bool() & ~union).any()


def test_scale_is_relative_to_background() -> None:
    ov = Overlay(k_min=1, k_max=1, scale=(0.5, 0.5), rotation=0.0, translate=0.0, seed=0)
    for h, w in ((32, 48), (64, 96)):
        out = ov(torch.zeros(2, 3, h, w), *_bank(s=16))
        x0, y0, x1, y1 = out.boxes[0, 0].tolist()
        side = 0.5 * min(h, w)
        assert abs((x1 - x0) - side) <= 2 and abs((y1 - y0) - side) <= 2
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        assert abs(cx - (w - 1) / 2 - 0.5) <= 1.5 and abs(cy - (h - 1) / 2 - 0.5) <= 1.5


def test_flip_mirrors_the_cutout() -> None:
    rgb, mask = _bank(1, 16)
    mask[:, :, :, 8:] = 0  # left half only
    kw = dict(k_min=1, k_max=1, scale=(0.5, 0.5), rotation=0.0, translate=0.0, seed=0)
    plain = Overlay(flip=0.0, **kw)(torch.zeros(1, 3, 32, 32), rgb, mask).mask[0, 0]
    flipped = Overlay(flip=1.0, **kw)(torch.zeros(1, 3, 32, 32), rgb, mask).mask[0, 0]
    cols_plain = plain.sum(0).nonzero().flatten()
    cols_flip = flipped.sum(0).nonzero().flatten()
    assert cols_plain.float().mean() < 15.5 < cols_flip.float().mean()


def test_seeded_reproducible_and_fresh_each_call() -> None:
    x, bank = _bg(), _bank()
    a = Overlay(seed=3)
    first, second = a(x, *bank), a(x, *bank)
    assert not torch.equal(first.mask, second.mask)  # new randomness every iteration
    b = Overlay(seed=3)
    assert torch.equal(b(x, *bank).overlay, first.overlay)
    a.reseed(3)
    assert torch.equal(a(x, *bank).overlay, first.overlay)
    g1, g2 = torch.Generator().manual_seed(9), torch.Generator().manual_seed(9)
    assert torch.equal(a(x, *bank, generator=g1).overlay, a(x, *bank, generator=g2).overlay)


def test_global_rng_when_unseeded() -> None:
    x, bank = _bg(), _bank()
    torch.manual_seed(0)
    o1 = Overlay()(x, *bank)
    torch.manual_seed(0)
    o2 = Overlay()(x, *bank)
    assert torch.equal(o1.overlay, o2.overlay)


def test_uint8_bank_matches_float_bank() -> None:
    g = torch.Generator().manual_seed(0)
    rgb = (torch.rand(3, 3, 16, 16, generator=g) * 255).round() / 255
    mask = (torch.rand(3, 1, 16, 16, generator=g) > 0.3).float()
    x = _bg()
    f = Overlay(seed=4)(x, rgb, mask)
    u = Overlay(seed=4)(x, (rgb * 255).round().to(torch.uint8), (mask * 255).to(torch.uint8))
    assert torch.allclose(f.overlay, u.overlay, atol=1e-5) and torch.equal(f.mask, u.mask)


def test_colour_jitter_changes_colour_not_geometry() -> None:
    x, bank = _bg(), _bank(colour=(0.6, 0.4, 0.2))
    plain = Overlay(seed=7)(x, *bank)
    jit = Overlay(seed=7, brightness=0.5, contrast=0.5, saturation=0.5, hue=0.2)(x, *bank)
    assert torch.equal(plain.mask, jit.mask)
    assert not torch.allclose(plain.overlay, jit.overlay)


def test_feather_fades_inward_only() -> None:
    x, bank = _bg(), _bank()
    kw = dict(k_min=1, k_max=1, seed=11, scale=(0.6, 0.6))
    hard, soft = Overlay(**kw)(x, *bank), Overlay(feather=2.0, **kw)(x, *bank)
    assert torch.equal(hard.mask, soft.mask)  # the support does not grow
    assert (soft.soft_mask <= hard.soft_mask + 1e-6).all()
    partial = lambda o: ((o.soft_mask > 0.01) & (o.soft_mask < 0.99)).sum()  # noqa: E731
    assert partial(soft) > 2 * partial(hard)


def test_affine_matrices_map_centre() -> None:
    m = affine_matrices(
        torch.tensor([2.0]),
        torch.tensor([90.0]),
        torch.tensor([[10.0, 20.0]]),
        torch.tensor([True]),
        (9, 5),
    )
    centre = torch.tensor([2.0, 4.0, 1.0])
    assert torch.allclose(m[0] @ centre, torch.tensor([10.0, 20.0]), atol=1e-5)
    corner = m[0] @ torch.tensor([0.0, 0.0, 1.0])  # flip x, rotate 90, scale 2
    a = math.radians(90)
    fx, fy = (0 - 2.0) * -1, 0 - 4.0
    expect = torch.tensor(
        [
            10 + 2 * (math.cos(a) * fx - math.sin(a) * fy),
            20 + 2 * (math.sin(a) * fx + math.cos(a) * fy),
        ]
    )
    assert torch.allclose(corner, expect.float(), atol=1e-4)


def test_mask_boxes() -> None:
    m = torch.zeros(2, 1, 10, 12)
    m[0, 0, 2:5, 3:9] = 1
    assert mask_boxes(m).tolist() == [[3.0, 2.0, 9.0, 5.0], [-1.0, -1.0, -1.0, -1.0]]


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(k_min=3, k_max=2), "k_min"),
        (dict(scale=(0.5, 0.2)), "scale"),
        (dict(hue=0.7), "hue"),
        (dict(flip=1.5), "flip"),
    ],
)
def test_bad_parameters(kw: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Overlay(**kw)


def test_bad_inputs() -> None:
    ov = Overlay()
    with pytest.raises(ValueError, match="bank is empty"):
        ov(_bg(), torch.zeros(0, 3, 8, 8), torch.zeros(0, 1, 8, 8))
    with pytest.raises(ValueError, match="cutout_masks"):
        ov(_bg(), torch.zeros(2, 3, 8, 8), torch.zeros(2, 1, 4, 4))
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        ov(torch.zeros(3, 8, 8), *_bank())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_same_result_on_cuda() -> None:
    x, bank = _bg(), _bank()
    cpu = Overlay(seed=5)(x, *bank)
    gpu = Overlay(seed=5)(x.cuda(), bank[0].cuda(), bank[1].cuda())
    assert torch.allclose(cpu.overlay, gpu.overlay.cpu(), atol=1e-4)
    assert (cpu.mask != gpu.mask.cpu()).float().mean() < 1e-3


def test_backgrounds_without_objects_stay_clean() -> None:
    ov = Overlay(k_min=0, k_max=1, seed=0, feather=1.0, brightness=0.2)
    x, bank = _bg(16), _bank()
    out = ov(x, *bank)
    empty = out.params.index[:, 0] < 0
    assert empty.any() and (~empty).any()
    assert torch.equal(out.overlay[empty], x[empty]) and out.mask[empty].sum() == 0
    assert (out.boxes[empty] == -1).all()
