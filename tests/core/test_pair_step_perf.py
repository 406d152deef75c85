"""The pair step's performance rewrites compute what they replaced (issue 11, item 2)."""

from __future__ import annotations

import torch

import blindkit.models.quantizer as qmod
from blindkit.losses import clean_first_reconstruction_loss, masked_mse, masked_reconstruction_loss
from blindkit.models.quantizer import VectorQuantizerEMA


def test_clean_first_loss_equals_zero_masks_concatenated() -> None:
    g = torch.Generator().manual_seed(0)
    x = torch.rand(6, 3, 8, 8, generator=g)
    recon = torch.rand(6, 3, 8, 8, generator=g, requires_grad=True)
    mask = (torch.rand(4, 1, 8, 8, generator=g) > 0.6).float() * torch.rand(4, 1, 8, 8, generator=g)
    full = torch.cat([torch.zeros(2, 1, 8, 8), mask])
    ref = masked_reconstruction_loss(x, recon, full)
    (g_ref,) = torch.autograd.grad(ref, recon)
    got = clean_first_reconstruction_loss(x, recon, 2, mask)
    (g_got,) = torch.autograd.grad(got, recon)
    assert torch.allclose(got, ref, rtol=1e-6) and torch.allclose(
        g_got, g_ref, rtol=1e-5, atol=1e-9
    )


def test_bf16_operands_promote_to_the_fp32_result() -> None:
    g = torch.Generator().manual_seed(1)
    x, w = torch.rand(2, 3, 8, 8, generator=g), torch.rand(2, 1, 8, 8, generator=g)
    pred = torch.rand(2, 3, 8, 8, generator=g).bfloat16()
    expected = ((x - pred.float()).pow(2) * w).sum() / (w.sum() * 3)
    got = masked_mse(x, pred, w)
    assert got.dtype == torch.float32 and torch.equal(got, expected)


def test_chunked_nearest_code_search_matches_one_matrix(monkeypatch) -> None:
    q = VectorQuantizerEMA(num_codes=16, dim=4)
    flat = torch.randn(1000, 4, generator=torch.Generator().manual_seed(2))
    e = q.embedding
    whole = torch.addmm((e * e).sum(1), flat, e.t(), alpha=-2.0).min(1).indices
    monkeypatch.setattr(qmod, "_SEARCH_CHUNK", 16 * 64)  # 64 rows at a time, ragged tail
    assert torch.equal(q.nearest(flat), whole)
