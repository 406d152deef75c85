from __future__ import annotations

from pathlib import Path

import pytest
import torch

from blindkit.checkpoint import load_vqvae
from blindkit.data import shape_pairs
from blindkit.evaluation.codebook import CodebookCounter, perplexity
from blindkit.evaluation.leakage import LatentLeakage, grid_mask, latent_leakage
from blindkit.models import QuantizerOutput, VQVAE2Encoding


def _encoding(top_idx: torch.Tensor, bottom_idx: torch.Tensor, dim: int = 4) -> VQVAE2Encoding:
    """An encoding whose quantised maps are the code index broadcast on ``dim`` channels."""

    def out(idx: torch.Tensor) -> QuantizerOutput:
        q = idx.float().unsqueeze(1).expand(-1, dim, -1, -1)
        z = torch.zeros(())
        return QuantizerOutput(q, idx, z, z, z, z)

    t, b = out(top_idx), out(bottom_idx)
    return VQVAE2Encoding(t.quantized, b.quantized, t.quantized, b.quantized, t, b)


def _mask_top_left(size: int = 32) -> torch.Tensor:
    m = torch.zeros(1, 1, size, size)
    m[..., :8, :8] = 1  # exactly top cell (0, 0), bottom cells (0:2, 0:2)
    return m


def test_grid_mask_is_the_covered_fraction() -> None:
    m = _mask_top_left()
    m[..., 8:10, 8:12] = 1  # 8 px of top cell (1, 1): 8 / 64
    top = grid_mask(m, (4, 4))
    assert top[0, 0, 0, 0] == 1 and top[0, 0, 1, 1] == pytest.approx(8 / 64)
    assert grid_mask(m, (8, 8))[0, 0, :2, :2].eq(1).all()
    assert top.sum() * 64 == pytest.approx(m.sum().item())


def test_leakage_inside_and_outside_the_mask() -> None:
    top_c, bot_c = torch.zeros(1, 4, 4, dtype=torch.long), torch.zeros(1, 8, 8, dtype=torch.long)
    top_o, bot_o = top_c.clone(), bot_c.clone()
    top_o[0, 0, 0] = 3  # the object changed the code of the covered top cell only
    bot_o[0, :2, :2] = 5
    bot_o[0, 7, 7] = 2  # and one bottom cell far away
    leak = latent_leakage(_encoding(top_c, bot_c), _encoding(top_o, bot_o), _mask_top_left())
    assert leak["top"]["inside"]["identical"].item() == 0.0
    assert leak["top"]["outside"]["identical"].item() == 1.0
    assert leak["top"]["inside"]["abs_diff"].item() == pytest.approx(3.0)
    assert leak["top"]["outside"]["abs_diff"].item() == 0.0
    assert leak["bottom"]["inside"]["abs_diff"].item() == pytest.approx(5.0)
    assert leak["bottom"]["outside"]["identical"].item() == pytest.approx(59 / 60)
    assert leak["bottom"]["outside"]["abs_diff"].item() == pytest.approx(2 / 60)
    assert leak["top"]["whole"]["identical"].item() == pytest.approx(15 / 16)
    assert leak["top"]["inside"]["area"].item() == pytest.approx(64.0)  # image pixels


def test_accumulator_skips_empty_masks() -> None:
    z4, z8 = torch.zeros(2, 4, 4, dtype=torch.long), torch.zeros(2, 8, 8, dtype=torch.long)
    mask = torch.cat([_mask_top_left(), torch.zeros(1, 1, 32, 32)])
    acc = LatentLeakage()
    acc.update(_encoding(z4, z8), _encoding(z4, z8), mask)
    s = acc.summary()
    assert s["n_images"] == 2 and s["skipped"] == {"inside": 1, "outside": 0, "whole": 0}
    assert s["identical_codes"]["top"]["inside"] == 1.0  # type: ignore[index]


def test_perplexity_and_counter(tiny_ckpts: dict[str, Path]) -> None:
    assert perplexity(torch.tensor([5, 5, 5, 5])) == pytest.approx(4.0)
    assert perplexity(torch.tensor([9, 0, 0])) == pytest.approx(1.0)
    assert perplexity(torch.zeros(3)) == 0.0
    net = load_vqvae(tiny_ckpts["blind"])
    counter = CodebookCounter(net)
    n = net.quantize_t.num_codes
    clean = _encoding(
        torch.zeros(1, 4, 4, dtype=torch.long), torch.zeros(1, 8, 8, dtype=torch.long)
    )
    over_t = torch.zeros(1, 4, 4, dtype=torch.long)
    over_t[0, 0, :2] = torch.tensor([1, 2])
    counter.update(clean, _encoding(over_t, torch.zeros(1, 8, 8, dtype=torch.long)))
    s = counter.summary()
    assert s["top"]["codes_only_in_overlay"] == 2 and s["bottom"]["codes_only_in_overlay"] == 0
    assert s["top"]["usage"] == pytest.approx(3 / n) and s["top"]["unused_codes"] == n - 3


@torch.no_grad()
def test_real_network_leaks_where_the_object_is(tiny_ckpts: dict[str, Path]) -> None:
    net = load_vqvae(tiny_ckpts["blind"])
    pairs = shape_pairs(8, 32, seed=7)
    x_c, x_o, m = (pairs[k] for k in ("image", "overlay", "overlay_mask"))
    enc_c = net.encode(x_c, update=False)
    same = latent_leakage(enc_c, net.encode(x_c.clone(), update=False), m)
    for level in ("top", "bottom"):
        assert same[level]["whole"]["abs_diff"].max().item() == 0.0
        assert same[level]["whole"]["identical"].min().item() == 1.0
    acc = LatentLeakage()
    acc.update(enc_c, net.encode(x_o, update=False), m)
    ident = acc.summary()["identical_codes"]["bottom"]  # type: ignore[index]
    # Barely trained (2 steps), the encoder is far from blind: codes change under the object.
    assert ident["inside"] < ident["outside"] <= 1.0


def test_shift_ratio_by_hand() -> None:
    """Shift over spread; the same background twice in a row is no pair of images."""
    top = torch.zeros(3, 4, 4, dtype=torch.long)
    bot_c = torch.zeros(3, 8, 8, dtype=torch.long)
    bot_c[1] = 4  # images 0 and 2 are one background (0), image 1 another (4)
    bot_o = bot_c.clone()
    bot_o[:, 0, :] += 2  # the object moves one row of 8 of the bottom grid by 2
    acc = LatentLeakage()
    acc.update(_encoding(top, bot_c), _encoding(top, bot_o), torch.zeros(3, 1, 32, 32))
    # latent: [top (upsampled) ; bottom] = 8 channels; the shift is 2 on 1/8 of the bottom
    # half: 2 * (1/8) * (1/2) per image; the spread |e_0 - e_1| = |e_1 - e_2| = 4 on the half
    shift, spread = 2 * (1 / 8) * 0.5, 4 * 0.5
    assert acc.shift_ratio() == pytest.approx(shift / spread)
    assert acc.summary()["latent_shift_ratio"] == pytest.approx(shift / spread)
    same = LatentLeakage()
    same.update(
        _encoding(top[:2], bot_c[[0, 0]]),
        _encoding(top[:2], bot_o[[0, 0]]),
        torch.zeros(2, 1, 32, 32),
    )
    assert same.shift_ratio() is None  # two pastes on one background: no spread to read it by
