"""The Siamese neural-blindness task of §III-A."""

from __future__ import annotations

from typing import Any, Literal

import torch
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable
from torch import Tensor

from blindkit.batch import BlindBatch, validate_blind_batch
from blindkit.losses import (
    BlindLossTerms,
    masked_reconstruction_loss,
    quantization_loss,
    siamese_latent_loss,
    siamese_loss,
    siamese_reconstruction_loss,
    total_loss,
    vq_loss,
)
from blindkit.models.vqvae2 import VQVAE2, VQVAE2Encoding
from blindkit.registry import register
from blindkit.tasks.base import VQTaskBase, default_optimizer

__all__ = ["BlindTask"]


@register("task", "blind")
class BlindTask(VQTaskBase):
    """Train a VQ-VAE-2 that cannot represent the classes pasted into x_c'.

    Both Siamese arms share one :class:`VQVAE2` and run as **one batched forward pass**:
    ``[x_c; x_c'; natural]`` concatenated on the batch axis. The loss is eq. (8),
    ``L = L_VQ + omega (L_l + gamma_o L_o)``, with

    * L_r (eq. 3) on x_c' outside M, on x_c in full (its mask is empty), and on natural
      images outside their own class masks: no reward for reconstructing the class;
    * L_q (eq. 1, EMA codebook) on every sample;
    * L_l (eq. 5) between the latents of x_c' and x_c;
    * L_o (eq. 6) between x_c and D(e_c') inside M.

    Args:
        net: the shared network (default sizes when ``None``).
        gamma_q: weight of L_q in eq. (4).
        gamma_o: weight of L_o in eq. (7).
        omega: weight of L_S in eq. (8).
        latent_target: ``"detach"`` makes e_c a fixed target of L_l (stop-gradient), so L_l
            moves only the overlaid arm towards the clean code and cannot pull the clean
            latent towards the object; ``"joint"`` back-propagates through both arms. The
            default is ``"detach"``: the clean arm is already anchored by L_r.
        latent_space: which latent L_l compares: ``"quantized"`` (e, the paper's), ``"pre"``
            (encoder outputs before quantisation, more gradient once codes agree), or
            ``"both"``. Default ``"quantized"``: in a measured probe (64 px COCO persons,
            bf16) adding the pre-quantisation term diverged after ~1,100 steps without
            clipping, while the quantised latent with clipping trained stably.
        codebook_update_from: which samples feed the EMA codebooks: ``"clean"`` (x_c
            only; the default, so no code is ever pulled towards the class), ``"clean+natural"``,
            or ``"all"`` (the overlaid arm too).
        mask_mode: ``"soft"`` uses the mask as given (feathered edges weigh partially);
            ``"binary"`` thresholds it at 0.5. Default ``"soft"``.
        optimizer: optimiser factory (Adam 3e-4).
        scheduler: optional LR scheduler factory.
        gradient_clip_norm: gradient-norm clipping (1.0) unless the Trainer sets its own.
        grid_size: images per row of the validation grid.
    """

    def __init__(
        self,
        net: VQVAE2 | None = None,
        gamma_q: float = 1.0,
        gamma_o: float = 1.0,
        omega: float = 1.0,
        latent_target: Literal["detach", "joint"] = "detach",
        latent_space: Literal["quantized", "pre", "both"] = "quantized",
        codebook_update_from: Literal["clean", "clean+natural", "all"] = "clean",
        mask_mode: Literal["soft", "binary"] = "soft",
        optimizer: OptimizerCallable = default_optimizer,
        scheduler: LRSchedulerCallable | None = None,
        gradient_clip_norm: float | None = 1.0,
        grid_size: int = 8,
    ) -> None:
        super().__init__(net, gamma_q, optimizer, scheduler, gradient_clip_norm, grid_size)
        self.gamma_o, self.omega = gamma_o, omega
        self.latent_target, self.latent_space = latent_target, latent_space
        self.codebook_update_from, self.mask_mode = codebook_update_from, mask_mode
        self._validated = False

    def _mask(self, m: Tensor) -> Tensor:
        return (m > 0.5).to(m.dtype) if self.mask_mode == "binary" else m

    def _update_mask(self, b: int, n_nat: int, device: torch.device) -> Tensor:
        clean = torch.ones(b, dtype=torch.bool, device=device)
        over = torch.full((b,), self.codebook_update_from == "all", device=device)
        nat = torch.full((n_nat,), self.codebook_update_from != "clean", device=device)
        return torch.cat([clean, over, nat])

    def _latent_pair(self, enc: VQVAE2Encoding, b: int) -> Tensor:
        def split(e: Tensor) -> tuple[Tensor, Tensor]:
            clean, over = e[:b], e[b : 2 * b]
            return (clean.detach() if self.latent_target == "detach" else clean), over

        loss = torch.zeros((), device=enc.quant_top.device)
        if self.latent_space in ("quantized", "both"):
            clean, over = split(enc.latent())
            loss = loss + siamese_latent_loss(over, clean)
        if self.latent_space in ("pre", "both"):
            clean, over = split(enc.pre_latent())
            loss = loss + siamese_latent_loss(over, clean)
        return loss

    def compute_losses(
        self, batch: BlindBatch, update: bool | None = None
    ) -> tuple[BlindLossTerms, Tensor, VQVAE2Encoding]:
        """One batched Siamese pass; returns the loss terms, the reconstructions and encoding.

        The reconstructions are ``[D(e_c); D(e_c'); D(e_nat)]`` along the batch axis.
        """
        if not self._validated:
            validate_blind_batch(batch)
            self._validated = True
        x_c, x_o, m = batch["image"], batch["overlay"], self._mask(batch["overlay_mask"])
        b = x_c.shape[0]
        parts = [x_c, x_o]
        nat = batch.get("natural")
        n_nat = 0 if nat is None else nat.shape[0]
        if nat is not None:
            parts.append(nat)
        x = torch.cat(parts)
        recon, enc = self.net(x, update, self._update_mask(b, n_nat, x.device))
        r_o = recon[b : 2 * b]
        # L_r over every reconstructed sample, masks zero for x_c: one area-normalised term.
        masks = [torch.zeros_like(m), m]
        if nat is not None:
            masks.append(self._mask(batch["natural_mask"]))
        l_r = masked_reconstruction_loss(x, recon, torch.cat(masks))
        l_q = quantization_loss(enc)
        l_vq = vq_loss(l_r, l_q, self.gamma_q)
        l_l = self._latent_pair(enc, b)
        l_o = siamese_reconstruction_loss(x_c, r_o, m)
        l_s = siamese_loss(l_l, l_o, self.gamma_o)
        terms = BlindLossTerms(total_loss(l_vq, l_s, self.omega), l_vq, l_r, l_q, l_s, l_l, l_o)
        return terms, recon, enc

    def training_step(self, batch: BlindBatch, batch_idx: int) -> Tensor:
        terms, _, enc = self.compute_losses(batch)
        d = terms.as_dict()
        self.log_terms(d, "train", batch["image"].shape[0])
        self.log_codebooks(enc, "train")
        self.check_finite(d)
        return terms.total

    def validation_step(self, batch: BlindBatch, batch_idx: int) -> None:
        terms, recon, enc = self.compute_losses(batch, update=False)
        b = batch["image"].shape[0]
        self.log_terms(terms.as_dict(), "val", b)
        self.log_codebooks(enc, "val")
        if batch_idx == 0:
            self.log_grid(
                "val/pairs",
                [batch["image"], batch["overlay"], recon[b : 2 * b], recon[:b]],
            )

    def test_step(self, batch: BlindBatch, batch_idx: int) -> None:
        terms, _, _ = self.compute_losses(batch, update=False)
        self.log_terms(terms.as_dict(), "test", batch["image"].shape[0])

    def predict_step(self, batch: dict[str, Tensor], batch_idx: int) -> Any:
        x = batch["overlay"] if "overlay" in batch else batch["image"]
        recon, enc = self.net(x, update=False)
        return {"reconstruction": recon.clamp(0, 1), "latent": enc.latent()}
