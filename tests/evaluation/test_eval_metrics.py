from __future__ import annotations

import math

import pytest
import torch
from torchmetrics.functional import mean_squared_error
from torchmetrics.functional.image import peak_signal_noise_ratio

from blindkit.evaluation.baselines import IdentityRestorer, OpenCVInpainter
from blindkit.evaluation.metrics import (
    PSNR_CAP_DB,
    RegionMetrics,
    per_image_mse,
    psnr_from_mse,
    region_metrics,
)


def _known_pair() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Target zeros; prediction 0.5 inside a 2x2 mask, 0.1 outside (8x8, 3 channels)."""
    target = torch.zeros(1, 3, 8, 8)
    mask = torch.zeros(1, 1, 8, 8)
    mask[..., 2:4, 3:5] = 1
    pred = torch.full_like(target, 0.1) * (1 - mask) + 0.5 * mask
    return pred, target, mask


def test_masked_psnr_on_a_known_pair() -> None:
    pred, target, mask = _known_pair()
    m = region_metrics(pred, target, mask)
    # Inside: every masked value is off by 0.5 -> MSE 0.25, PSNR 10 log10(1 / 0.25).
    assert m["inside"]["l1"].item() == pytest.approx(0.5)
    assert m["inside"]["mse"].item() == pytest.approx(0.25)
    assert m["inside"]["psnr"].item() == pytest.approx(10 * math.log10(4.0))
    assert m["inside"]["area"].item() == 4
    # Outside: off by 0.1 -> MSE 0.01, 20 dB; the 4 masked pixels are not counted there.
    assert m["outside"]["mse"].item() == pytest.approx(0.01)
    assert m["outside"]["psnr"].item() == pytest.approx(20.0)
    # Whole image: (4 * 0.25 + 60 * 0.01) / 64.
    assert m["whole"]["mse"].item() == pytest.approx((4 * 0.25 + 60 * 0.01) / 64)


def test_per_image_mse_does_not_count_zeros_outside_the_mask() -> None:
    pred, target, mask = _known_pair()
    mse, area = per_image_mse(pred * mask, target, mask)
    # A mean over all pixels with zeros outside would give 4 * 0.25 / 64; ours is 0.25.
    assert mse.item() == pytest.approx(0.25)
    assert area.item() == 4


def test_whole_image_matches_torchmetrics() -> None:
    g = torch.Generator().manual_seed(0)
    a, b = torch.rand(3, 3, 16, 16, generator=g), torch.rand(3, 3, 16, 16, generator=g)
    m = region_metrics(a, b, torch.zeros(3, 1, 16, 16))
    for i in range(3):
        assert m["whole"]["mse"][i].item() == pytest.approx(mean_squared_error(a[i], b[i]).item())
        ref = peak_signal_noise_ratio(a[i], b[i], data_range=1.0).item()
        assert m["whole"]["psnr"][i].item() == pytest.approx(ref, rel=1e-5)


def test_empty_mask_is_skipped_and_counted() -> None:
    pred, target, mask = _known_pair()
    pred2 = torch.cat([pred, torch.full_like(pred, 0.3)])
    target2 = torch.cat([target, target])
    mask2 = torch.cat([mask, torch.zeros_like(mask)])
    acc = RegionMetrics()
    acc.update(pred2, target2, mask2)
    means = acc.means()
    assert means["inside"].n == 1 and means["inside"].skipped == 1
    assert means["inside"].mse == pytest.approx(0.25)  # the empty image adds nothing
    assert means["outside"].n == 2 and means["outside"].skipped == 0
    assert means["outside"].mse == pytest.approx((0.01 + 0.09) / 2)


def test_full_mask_skips_outside_and_nothing_scored_gives_none() -> None:
    x = torch.rand(1, 3, 8, 8)
    acc = RegionMetrics()
    acc.update(x, x * 0.5, torch.ones(1, 1, 8, 8))
    means = acc.means()
    assert means["outside"].n == 0 and means["outside"].skipped == 1
    assert means["outside"].psnr is None and means["inside"].psnr is not None


def test_psnr_of_an_exact_match_is_capped() -> None:
    assert psnr_from_mse(torch.tensor([0.0])).item() == pytest.approx(PSNR_CAP_DB)
    assert psnr_from_mse(torch.tensor([0.01])).item() == pytest.approx(20.0)


def test_shape_errors_name_the_shapes() -> None:
    with pytest.raises(ValueError, match=r"weight must be \(B, 1, H, W\)"):
        per_image_mse(torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 8))


def test_opencv_inpainting_uses_the_mask() -> None:
    clean = torch.full((2, 3, 32, 32), 0.4)
    mask = torch.zeros(2, 1, 32, 32)
    mask[..., 10:18, 12:22] = 1
    overlay = clean * (1 - mask) + mask  # a white box
    for method in ("telea", "navier_stokes"):
        out = OpenCVInpainter(method)(overlay, mask)  # type: ignore[arg-type]
        inside = region_metrics(out, clean, mask)["inside"]["mse"]
        outside = region_metrics(out, clean, mask)["outside"]["mse"]
        assert torch.all(inside < 1e-3), method  # filled from the flat surroundings
        assert torch.all(outside < 1e-5), method  # untouched (8-bit rounding only)
    ident = region_metrics(IdentityRestorer()(overlay, mask), clean, mask)
    assert ident["inside"]["mse"][0].item() == pytest.approx(0.36)
