"""Batches for the metric-state tests, shared with the 2-process worker (``metric_ddp_worker.py``).

Six batches of uneven sizes at 16 px; batches 1 and 3 have only empty masks (so a rank that
gets only those has no image inside M), one image of batch 0 is an exact match (PSNR capped).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from blindkit.downstream.metrics import PoseErrorMetric
from blindkit.evaluation.leakage import LatentLeakage
from blindkit.evaluation.metrics import MaskedPSNR, RegionMetrics
from blindkit.evaluation.probe import ProbeFeatures
from blindkit.models.quantizer import QuantizerOutput
from blindkit.models.vqvae2 import VQVAE2Encoding

SIZES = (3, 2, 4, 1, 3, 2)
#: The batches of two simulated ranks: rank 1 has no image inside M.
RANK_BATCHES = ([0, 2, 4, 5], [1, 3])


def image_batches() -> list[tuple[Tensor, Tensor, Tensor]]:
    """``(pred, target, mask)`` batches."""
    g = torch.Generator().manual_seed(0)
    out = []
    for i, b in enumerate(SIZES):
        target = torch.rand(b, 3, 16, 16, generator=g)
        pred = (target + 0.2 * torch.rand(b, 3, 16, 16, generator=g)).clamp(0, 1)
        mask = (torch.rand(b, 1, 16, 16, generator=g) > 0.7).float()
        if i in (1, 3):
            mask.zero_()
        if i == 0:
            pred[0] = target[0]
        out.append((pred, target, mask))
    return out


def _encoding(top_idx: Tensor, bottom_idx: Tensor, dim: int = 2) -> VQVAE2Encoding:
    """An encoding whose quantised maps are the code index broadcast on ``dim`` channels."""

    def out(idx: Tensor) -> QuantizerOutput:
        q = idx.float().unsqueeze(1).expand(-1, dim, -1, -1)
        z = torch.zeros(())
        return QuantizerOutput(q, idx, z, z, z, z)

    t, b = out(top_idx), out(bottom_idx)
    return VQVAE2Encoding(t.quantized, b.quantized, t.quantized, b.quantized, t, b)


def encodings() -> list[tuple[VQVAE2Encoding, VQVAE2Encoding, Tensor]]:
    """``(clean, overlay, mask)`` encodings (top 2x2, bottom 4x4 grids) for each image batch."""
    g = torch.Generator().manual_seed(1)
    out = []
    for _, _, mask in image_batches():
        b = mask.shape[0]
        top_c = torch.randint(0, 4, (b, 2, 2), generator=g)
        bot_c = torch.randint(0, 4, (b, 4, 4), generator=g)
        bot_o = bot_c.clone()
        bot_o[:, :2] = torch.randint(0, 4, (b, 2, 4), generator=g)
        out.append((_encoding(top_c, bot_c), _encoding(top_c, bot_o), mask))
    return out


def pose_batches() -> list[tuple[Tensor, Tensor, Tensor, Tensor]]:
    """``(pred_t, pred_q, true_t, true_q)`` batches."""
    g = torch.Generator().manual_seed(2)
    out = []
    for b in SIZES:
        q = torch.nn.functional.normalize(torch.randn(b, 4, generator=g), dim=-1)
        pq = torch.nn.functional.normalize(q + 0.1 * torch.randn(b, 4, generator=g), dim=-1)
        t = torch.randn(b, 3, generator=g)
        out.append((t + torch.randn(b, 3, generator=g), pq, t, q))
    return out


def metrics() -> dict[str, Any]:
    """Fresh metrics, one of each kind."""
    return {
        "regions": RegionMetrics(),
        "psnr_inside": MaskedPSNR("inside"),
        "leakage": LatentLeakage(),
        "probe": ProbeFeatures(),
        "pose": PoseErrorMetric(),
    }


def feed(ms: dict[str, Any], batches: list[int]) -> dict[str, Any]:
    """Update every metric with the batches numbered ``batches``."""
    images, encs, poses = image_batches(), encodings(), pose_batches()
    for i in batches:
        ms["regions"].update(*images[i])
        ms["psnr_inside"].update(*images[i])
        ms["leakage"].update(*encs[i])
        ms["probe"].update(encs[i][0].latent(), encs[i][1].latent())
        ms["pose"].update(*poses[i])
    return ms


def results(ms: dict[str, Any]) -> dict[str, Any]:
    """JSON-ready figures of every metric (synchronised under DDP)."""
    clean, over = ms["probe"].compute()
    return {
        "regions": {r: mm.as_dict() for r, mm in ms["regions"].compute().items()},
        "psnr_inside": float(ms["psnr_inside"].compute()),
        "leakage": ms["leakage"].compute(),
        "probe_rows": sorted(map(tuple, torch.cat([clean, over], 1).tolist())),
        "pose": ms["pose"].compute().summary(),
    }
