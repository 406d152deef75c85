"""The non-blind VQ-VAE-2 task: the paper's "Non-Blind" baseline."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable
from torch import Tensor

from blindkit.losses import VQLossTerms, masked_mse, quantization_loss, vq_loss
from blindkit.models.vqvae2 import VQVAE2, VQVAE2Encoding
from blindkit.registry import register
from blindkit.tasks.base import VQTaskBase

__all__ = ["VQVAETask"]


@register("task", "vqvae")
class VQVAETask(VQTaskBase):
    """Plain VQ-VAE-2 training: L = L_r (eq. 2) + gamma_q L_q (eq. 1).

    The same model and optimiser as :class:`~blindkit.tasks.BlindTask`, but no mask and no
    Siamese term.

    It reads the images under ``image_keys`` of a batch and concatenates them, so it trains on
    exactly the pixels a blinding run sees (x_c, x_c' and natural images, all reconstructed
    in full): the fair non-blind baseline.

    Args:
        net: the network (default sizes when ``None``).
        gamma_q: weight of L_q.
        image_keys: batch keys to reconstruct; missing keys are skipped.
        optimizer: optimiser factory; ``None``: Adam 3e-4 (:mod:`blindkit.optim`).
        scheduler: optional LR scheduler factory.
        gradient_clip_norm: gradient-norm clipping unless the Trainer sets its own.
        grid_size: images per row of the validation grid.
        weights: a checkpoint whose network starts a fresh fit (the warm start;
            :class:`~blindkit.tasks.base.VQTaskBase`).
    """

    def __init__(
        self,
        net: VQVAE2 | None = None,
        gamma_q: float = 1.0,
        image_keys: Sequence[str] = ("image", "overlay", "natural"),
        optimizer: OptimizerCallable | None = None,
        scheduler: LRSchedulerCallable | None = None,
        gradient_clip_norm: float | None = 1.0,
        grid_size: int = 8,
        weights: str | None = None,
    ) -> None:
        super().__init__(net, gamma_q, optimizer, scheduler, gradient_clip_norm, grid_size, weights)
        self.image_keys = tuple(image_keys)

    def _images(self, batch: dict[str, Tensor]) -> Tensor:
        parts = [batch[k] for k in self.image_keys if k in batch]
        if not parts:
            raise KeyError(f"batch has none of the keys {self.image_keys}; got {sorted(batch)}")
        return torch.cat(parts) if len(parts) > 1 else parts[0]

    def compute_losses(
        self, batch: dict[str, Tensor], update: bool | None = None
    ) -> tuple[VQLossTerms, Tensor, VQVAE2Encoding]:
        """One pass: the loss terms, the reconstructions and the encoding.

        The reconstructions are those of the images under ``image_keys``, concatenated in
        that order along the batch axis.
        """
        x = self._images(batch)
        recon, enc = self.net(x, update)
        l_r = masked_mse(x, recon, torch.ones_like(x[:, :1]))
        l_q = quantization_loss(enc)
        return VQLossTerms(vq_loss(l_r, l_q, self.gamma_q), l_r, l_q), recon, enc

    def _step(self, batch: dict[str, Tensor], stage: str) -> tuple[VQLossTerms, Tensor]:
        terms, recon, enc = self.compute_losses(batch)
        self.log_terms(terms.as_dict(), stage, recon.shape[0])
        self.log_codebooks(enc, stage)
        return terms, recon

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        terms, _ = self._step(batch, "train")
        self.check_finite(terms.as_dict())
        return terms.total

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        _, recon = self._step(batch, "val")
        if batch_idx == 0:
            self.log_grid("val/reconstruction", [self._images(batch), recon])

    def test_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        self._step(batch, "test")

    def predict_step(self, batch: dict[str, Tensor], batch_idx: int) -> Any:
        recon, enc = self.net(self._images(batch), update=False)
        return {"reconstruction": recon.clamp(0, 1), "latent": enc.latent()}
