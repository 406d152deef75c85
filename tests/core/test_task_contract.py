"""One optimiser-factory convention and one ``compute_losses`` contract for every task."""

from __future__ import annotations

import torch
from torch import nn

from blindkit.downstream.base import DownstreamTask
from blindkit.losses import BlindLossTerms, VQLossTerms
from blindkit.models.vqvae2 import VQVAE2
from blindkit.tasks import BlindTask, VQVAETask


def _net() -> VQVAE2:
    return VQVAE2(channels=8, res_channels=4, embed_dim=4, num_codes=8)


def _batch() -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    m = torch.zeros(2, 1, 16, 16)
    m[:, :, 4:10, 4:10] = 1.0
    return {
        "image": torch.rand(2, 3, 16, 16, generator=g),
        "overlay": torch.rand(2, 3, 16, 16, generator=g),
        "overlay_mask": m,
    }


def test_every_task_returns_terms_reconstructions_encoding() -> None:
    torch.manual_seed(0)
    for task, kind, n in (
        (VQVAETask(_net()), VQLossTerms, 4),
        (BlindTask(_net()), BlindLossTerms, 4),
    ):
        terms, recon, enc = task.compute_losses(_batch(), update=False)
        assert isinstance(terms, kind) and recon.shape == (n, 3, 16, 16)
        assert terms.as_dict()["loss"] is terms.total and enc.latent().shape[0] == n
    terms, _, _ = VQVAETask(_net()).compute_losses(_batch(), update=False)
    assert list(terms.as_dict()) == ["loss", "loss_r", "loss_q"]


def test_none_means_the_tasks_default_and_a_factory_wins() -> None:
    opt = VQVAETask(_net()).configure_optimizers()
    assert isinstance(opt, torch.optim.Adam) and opt.defaults["lr"] == 3e-4
    sgd = BlindTask(_net(), optimizer=lambda p: torch.optim.SGD(p, lr=0.5)).configure_optimizers()
    assert isinstance(sgd, torch.optim.SGD)
    down = DownstreamTask(nn.Conv2d(3, 4, 1), nn.Conv2d(4, 2, 1))
    opt = down.configure_optimizers()
    assert isinstance(opt, torch.optim.Adam) and opt.defaults["lr"] == 1e-4
    assert all(p.requires_grad for g in opt.param_groups for p in g["params"])  # frozen left out
    sched = VQVAETask(
        _net(), scheduler=lambda o: torch.optim.lr_scheduler.StepLR(o, 1)
    ).configure_optimizers()
    assert isinstance(sched["lr_scheduler"], torch.optim.lr_scheduler.StepLR)
