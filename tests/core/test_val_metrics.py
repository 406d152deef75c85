"""BlindTask's validation figures are torchmetrics Metrics: epoch means over every image."""

from __future__ import annotations

import math

import lightning.pytorch as pl
import pytest
import torch
from torch.utils.data import DataLoader

from blindkit.data import shape_pairs
from blindkit.models import VQVAE2
from blindkit.tasks import BlindTask
from blindkit.tasks.collapse import latent_shift_ratio


def _batches() -> list[dict[str, torch.Tensor]]:
    """Uneven batches of 32 px pairs; the second is one image with an empty mask, and one
    image of the third has an empty mask too (a mean of batch means would weigh it)."""
    pairs = shape_pairs(8, 32, seed=5)
    keys = ("image", "overlay", "overlay_mask")
    out = []
    for lo, hi in ((0, 3), (3, 4), (4, 8)):
        out.append({k: pairs[k][lo:hi].clone() for k in keys})
    out[1]["overlay_mask"].zero_()
    out[1]["overlay"] = out[1]["image"].clone()
    out[2]["overlay_mask"][1].zero_()
    out[2]["overlay"][1] = out[2]["image"][1]
    return out


def _by_hand(task: BlindTask, batches: list[dict[str, torch.Tensor]]) -> dict[str, float]:
    psnr: dict[str, list[float]] = {"inside": [], "outside": []}
    ratios, weights = [], []
    task.eval()
    with torch.no_grad():
        for batch in batches:
            _, recon, enc = task.compute_losses(batch, update=False)
            b = batch["image"].shape[0]
            r_o = recon[b : 2 * b].clamp(0, 1)
            m = (batch["overlay_mask"] > 0.5).float()
            for name, w in (("inside", m), ("outside", 1 - m)):
                for i in range(b):
                    area = float(w[i].sum()) * 3
                    if area == 0:
                        continue
                    mse = float(((r_o[i] - batch["image"][i]) ** 2 * w[i]).sum()) / area
                    psnr[name].append(10 * math.log10(1 / max(mse, 1e-10)))
            ratio = float(latent_shift_ratio(enc.latent()[:b], enc.latent()[b : 2 * b]))
            if math.isfinite(ratio):
                ratios.append(ratio * b)
                weights.append(b)
    return {
        "val/psnr_inside": sum(psnr["inside"]) / len(psnr["inside"]),
        "val/psnr_outside": sum(psnr["outside"]) / len(psnr["outside"]),
        "val/latent_shift_ratio": sum(ratios) / sum(weights),
        "n_inside": len(psnr["inside"]),
    }


def test_validation_figures_are_means_over_the_epochs_images(tiny_net_kwargs) -> None:
    torch.manual_seed(0)
    task = BlindTask(VQVAE2(**tiny_net_kwargs), grid_size=0)
    batches = _batches()
    trainer = pl.Trainer(
        accelerator="cpu",
        devices=1,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    (logged,) = trainer.validate(
        task,
        dataloaders=DataLoader(batches, batch_size=None),
        verbose=False,  # type: ignore[arg-type]
    )
    expected = _by_hand(task, batches)
    assert expected["n_inside"] == 6  # the empty mask is skipped, not scored as 0 or 100 dB
    for key in ("val/psnr_inside", "val/psnr_outside", "val/latent_shift_ratio"):
        assert logged[key] == pytest.approx(expected[key], rel=1e-4), key
    # the Metrics' states are not checkpointed: the state dict is the network's and buffers
    assert not any("psnr" in k or "shift_ratio" in k for k in task.state_dict())
