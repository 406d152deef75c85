"""The Siamese neural-blindness task of §III-A."""

from __future__ import annotations

import math
from typing import Any, Literal

import torch
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable
from lightning.pytorch.utilities import rank_zero_warn
from torch import Tensor
from torchmetrics import MeanMetric

from blindkit.batch import BlindBatch, validate_blind_batch
from blindkit.evaluation.metrics import MaskedPSNR
from blindkit.losses import (
    BlindLossTerms,
    clean_first_reconstruction_loss,
    code_agreement_loss,
    quantization_loss,
    siamese_latent_loss,
    siamese_loss,
    siamese_reconstruction_loss,
    total_loss,
    vq_loss,
)
from blindkit.models.vqvae2 import VQVAE2, VQVAE2Encoding
from blindkit.registry import register
from blindkit.tasks.base import VQTaskBase
from blindkit.tasks.collapse import CollapseMonitor, latent_shift_ratio

__all__ = ["BlindTask"]


@register("task", "blind")
class BlindTask(VQTaskBase):
    """Train a VQ-VAE-2 that cannot represent the classes pasted into x_c'.

    Both Siamese arms share one :class:`VQVAE2` and run as **one batched forward pass**:
    ``[x_c; x_c'; natural]`` concatenated on the batch axis. The loss is eq. (8),
    ``L = L_VQ + omega (L_l + gamma_o L_o)``, with the defaults measured in
    ``docs/blindness.md`` (eq. 5 as a code-agreement term, L_o per image pixel, omega 0.15, off
    for the first quarter of the run and ramped over the second); ``omega=1,
    latent_loss="l1", overlay_area="mask", omega_warmup=0, omega_ramp=0`` is the paper's exact
    form
    (``recipes/model/blind_paper.yaml``). The terms:

    * L_r (eq. 3) on x_c' outside M, on x_c in full (its mask is empty), and on natural
      images outside their own class masks: no reward for reconstructing the class;
    * L_q (eq. 1, EMA codebook) on every sample;
    * L_l (eq. 5) between the latents of x_c' and x_c;
    * L_o (eq. 6) between x_c and D(e_c') inside M.

    M is the batch's ``overlay_mask`` as it comes: whether it is binary or the soft compositing
    weight is decided once, by the data (``BlindDataModule(mask_mode=...)``).

    Args:
        net: the shared network (default sizes when ``None``).
        gamma_q: weight of L_q in eq. (4).
        gamma_o: weight of L_o in eq. (7).
        omega: weight of L_S in eq. (8). Default 0.15: with the code-agreement L_l, omega 1
            cost 1.4-2.5 dB of reconstruction outside M on held-out data; 0.3 cost 0.2-1.5 dB
            and missed the 1 dB bound on COCO128 person (two seeds) and on one car-park seed of
            four; 0.15 cost at most 0.7 dB on every run measured, for 0.2-0.5 dB less removed
            inside M, still 2.4-4.8 dB more than the non-blind model on the car park
            (``docs/blindness.md``); the paper's value is 1.
        latent_loss: the form of L_l. ``"l1"`` is eq. (5) as written, ``||e_c' - e_c||_1`` on
            the latent chosen by ``latent_space``; ``"code"`` is
            :func:`~blindkit.losses.code_agreement_loss` on each level, the overlaid arm's
            pre-quantisation vectors pulled onto the clean arm's codes (its gradient vanishes
            once the codes agree, and it keeps the encoder on its codebook). Default
            ``"code"``: with ``"l1"`` the commitment loss rose 500-fold, the gradient norm
            100-fold and the encoder collapsed (``docs/blindness.md``).
        overlay_area: the normaliser of L_o (eq. 6): ``"mask"`` (per pixel inside M) or
            ``"image"`` (per image pixel, the scale of L_r; the default); see
            :func:`~blindkit.losses.siamese_reconstruction_loss`.
        omega_warmup: the fraction of the run (of ``trainer.max_steps``) trained with
            ``omega = 0`` first (a VQ-VAE-2 on every arm, the class never rewarded), so the
            Siamese terms start from an encoder that already represents the images. A
            fraction, so one recipe keeps its schedule when ``max_steps`` changes.
        omega_ramp: the fraction of the run, after the warm-up, over which ``omega`` rises
            linearly to its value. Outside a training run (no Trainer attached) the schedule
            is off and ``omega`` applies as is.
        balance: ``"none"`` weighs L_S by ``omega`` as in eq. (8). ``"gradnorm"`` (a
            documented departure) rescales L_S every ``balance_every`` steps so that its
            gradient at the bottom pre-quantisation layer (``net.quantize_conv_b``, the last
            layer both terms pass through) is ``omega`` times the gradient of L_VQ there:
            ``omega`` then means "how much the Siamese term may steer the shared encoder
            relative to reconstruction", whatever the terms' raw scales (as VQGAN's adaptive
            weight balances its GAN term). Measured without it, the Siamese gradient was
            10-200 times the reconstruction's and the encoder collapsed.
        balance_every: steps between two measurements of the gradient ratio (an EMA of
            them is used in between).
        balance_max: upper bound of the scale applied to L_S.
        latent_target: (``latent_loss="l1"``) ``"detach"`` makes e_c a fixed target of L_l (stop-gradient), so L_l
            moves only the overlaid arm towards the clean code and cannot pull the clean
            latent towards the object; ``"joint"`` back-propagates through both arms. The
            default is ``"detach"``: the clean arm is already anchored by L_r.
        latent_space: (``latent_loss="l1"``) which latent L_l compares: ``"quantized"`` (e, the paper's), ``"pre"``
            (encoder outputs before quantisation, more gradient once codes agree), or
            ``"both"``. Default ``"quantized"``: in a measured probe (64 px COCO persons,
            bf16) adding the pre-quantisation term diverged after ~1,100 steps without
            clipping, while the quantised latent with clipping trained stably.
        codebook_update_from: which samples feed the EMA codebooks: ``"clean"`` (x_c
            only; the default, so no code is ever pulled towards the class), ``"clean+natural"``,
            or ``"all"`` (the overlaid arm too).
        optimizer: optimiser factory; ``None``: Adam 3e-4 (:mod:`blindkit.optim`).
        scheduler: optional LR scheduler factory.
        gradient_clip_norm: gradient-norm clipping (1.0) unless the Trainer sets its own.
        grid_size: images per row of the validation grid.
        weights: a checkpoint whose network starts a fresh fit (the warm start;
            :class:`~blindkit.tasks.base.VQTaskBase`).
    """

    def __init__(
        self,
        net: VQVAE2 | None = None,
        gamma_q: float = 1.0,
        gamma_o: float = 1.0,
        omega: float = 0.15,
        latent_loss: Literal["l1", "code"] = "code",
        overlay_area: Literal["mask", "image"] = "image",
        omega_warmup: float = 0.25,
        omega_ramp: float = 0.25,
        balance: Literal["none", "gradnorm"] = "none",
        balance_every: int = 10,
        balance_max: float = 100.0,
        latent_target: Literal["detach", "joint"] = "detach",
        latent_space: Literal["quantized", "pre", "both"] = "quantized",
        codebook_update_from: Literal["clean", "clean+natural", "all"] = "clean",
        optimizer: OptimizerCallable | None = None,
        scheduler: LRSchedulerCallable | None = None,
        gradient_clip_norm: float | None = 1.0,
        grid_size: int = 8,
        weights: str | None = None,
    ) -> None:
        super().__init__(net, gamma_q, optimizer, scheduler, gradient_clip_norm, grid_size, weights)
        if latent_loss not in ("l1", "code"):
            raise ValueError(f"latent_loss must be 'l1' or 'code', got {latent_loss!r}")
        if not (0.0 <= omega_warmup < 1.0 and 0.0 <= omega_ramp <= 1.0 - omega_warmup):
            raise ValueError(
                "omega_warmup and omega_ramp are fractions of the run with "
                f"0 <= omega_warmup < 1 and omega_warmup + omega_ramp <= 1, got {omega_warmup} "
                f"and {omega_ramp}"
            )
        if balance not in ("none", "gradnorm"):
            raise ValueError(f"balance must be 'none' or 'gradnorm', got {balance!r}")
        if balance_every < 1 or balance_max <= 0:
            raise ValueError(
                f"balance_every must be >= 1 and balance_max > 0, got {balance_every}, "
                f"{balance_max}"
            )
        self.balance, self.balance_every, self.balance_max = balance, balance_every, balance_max
        # The current scale of L_S under balance="gradnorm" (saved with the checkpoint);
        # negative until first measured.
        self.siamese_scale: Tensor
        self.register_buffer("siamese_scale", torch.tensor(-1.0))
        self.gamma_o, self.omega = gamma_o, omega
        self.latent_loss = latent_loss
        if overlay_area not in ("mask", "image"):
            raise ValueError(f"overlay_area must be 'mask' or 'image', got {overlay_area!r}")
        self.overlay_area = overlay_area
        self.omega_warmup, self.omega_ramp = omega_warmup, omega_ramp
        self.latent_target, self.latent_space = latent_target, latent_space
        self.codebook_update_from = codebook_update_from
        self._validated = False
        self._omega_eff = omega
        self._grad_norms: tuple[float, float] | None = None
        self.monitor = CollapseMonitor()
        # Validation figures as torchmetrics Metrics: accumulated over the epoch, synchronised
        # across DDP ranks (their states are not saved in checkpoints).
        self.val_psnr_inside = MaskedPSNR("inside")
        self.val_psnr_outside = MaskedPSNR("outside")
        self.val_shift_ratio = MeanMetric(nan_strategy="ignore")

    def _update_mask(self, b: int, n_nat: int, device: torch.device) -> Tensor:
        clean = torch.ones(b, dtype=torch.bool, device=device)
        over = torch.full((b,), self.codebook_update_from == "all", device=device)
        nat = torch.full((n_nat,), self.codebook_update_from != "clean", device=device)
        return torch.cat([clean, over, nat])

    def omega_at(self, step: int, total: int | None = None) -> float:
        """The weight of L_S at optimiser step ``step`` of ``total`` (warm-up, then a ramp).

        ``total`` defaults to the trainer's ``max_steps`` (or its estimate of the run's steps);
        without a schedule it is not needed.
        """
        if self.omega_warmup <= 0 and self.omega_ramp <= 0:
            return self.omega
        if total is None:
            total = self._total_steps()
        warm, ramp = self.omega_warmup * total, self.omega_ramp * total
        if step < warm:
            return 0.0
        if ramp <= 0:
            return self.omega
        return self.omega * min(1.0, (step - warm + 1) / ramp)

    def _total_steps(self) -> int:
        trainer = self._trainer
        if trainer is None:
            raise RuntimeError(
                "BlindTask(omega_warmup/omega_ramp) needs the run's length: attach a Trainer "
                "or call omega_at(step, total)"
            )
        if trainer.max_steps and trainer.max_steps > 0:
            return int(trainer.max_steps)
        total = trainer.estimated_stepping_batches
        if not math.isfinite(total):
            raise ValueError(
                "BlindTask(omega_warmup/omega_ramp) are fractions of the run: set "
                "trainer.max_steps or max_epochs"
            )
        return int(total)

    def _balanced_scale(self, l_vq: Tensor, l_s: Tensor) -> float:
        """The scale of L_S: 1, or under ``"gradnorm"`` the EMA of ``|g_VQ| / |g_S|``."""
        if self.balance == "none":
            return 1.0
        scale = float(self.siamese_scale)
        measure = scale < 0 or self.global_step % self.balance_every == 0
        if self.training and torch.is_grad_enabled() and l_s.requires_grad and measure:
            w = self.net.quantize_conv_b.weight
            (g_vq,) = torch.autograd.grad(l_vq, w, retain_graph=True, allow_unused=True)
            (g_s,) = torch.autograd.grad(l_s, w, retain_graph=True, allow_unused=True)
            if g_vq is not None and g_s is not None:
                n_vq, n_s = float(g_vq.float().norm()), float(g_s.float().norm())
                ratio = min(self.balance_max, n_vq / max(n_s, 1e-12))
                scale = ratio if scale < 0 else 0.8 * scale + 0.2 * ratio
                self.siamese_scale.fill_(scale)
                self._grad_norms = (n_vq, n_s)
        return scale if scale >= 0 else 1.0

    def _latent_pair(self, enc: VQVAE2Encoding, b: int) -> Tensor:
        if self.latent_loss == "code":
            return code_agreement_loss(
                enc.pre_top[b : 2 * b], enc.quant_top[:b]
            ) + code_agreement_loss(enc.pre_bottom[b : 2 * b], enc.quant_bottom[:b])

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
        """One batched Siamese pass: the loss terms, the reconstructions and the encoding.

        The contract of :meth:`VQTaskBase.compute_losses`. The reconstructions are ``[D(e_c); D(e_c'); D(e_nat)]`` along the batch axis.
        """
        if not self._validated:
            validate_blind_batch(batch)
            self._validated = True
        # M as the data made it: binary or soft is the datamodule's one decision (mask_mode).
        x_c, x_o, m = batch["image"], batch["overlay"], batch["overlay_mask"]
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
        # (Summed per arm, so x_c's all-zero mask is never built: issue 11, perf only.)
        rest = m if nat is None else torch.cat([m, batch["natural_mask"]])
        l_r = clean_first_reconstruction_loss(x, recon, b, rest)
        l_q = quantization_loss(enc)
        l_vq = vq_loss(l_r, l_q, self.gamma_q)
        l_l = self._latent_pair(enc, b)
        l_o = siamese_reconstruction_loss(x_c, r_o, m, self.overlay_area)
        l_s = siamese_loss(l_l, l_o, self.gamma_o)
        # The schedule belongs to a training run: outside one (no Trainer) omega is used as is.
        scheduled = self.training and self._trainer is not None
        omega = self.omega_at(self.global_step) if scheduled else self.omega
        if omega > 0:
            omega = omega * self._balanced_scale(l_vq, l_s)
        self._omega_eff = omega
        terms = BlindLossTerms(total_loss(l_vq, l_s, omega), l_vq, l_r, l_q, l_s, l_l, l_o)
        return terms, recon, enc

    def training_step(self, batch: BlindBatch, batch_idx: int) -> Tensor:
        terms, _, enc = self.compute_losses(batch)
        d = terms.as_dict()
        self.log_terms(d, "train", batch["image"].shape[0])
        self.log("train/omega", float(self._omega_eff), on_step=True, on_epoch=False)
        if self._grad_norms is not None:
            self.log("train/grad_vq", self._grad_norms[0], on_step=True, on_epoch=False)
            self.log("train/grad_s", self._grad_norms[1], on_step=True, on_epoch=False)
        self.log_codebooks(enc, "train")
        self.check_finite(d)
        warning = self.monitor.update(
            self.global_step, terms.recon, terms.latent, self._omega_eff > 0
        )
        if warning is not None:
            rank_zero_warn(warning)
        return terms.total

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        super().on_save_checkpoint(checkpoint)
        checkpoint["blindkit_collapse_monitor"] = self.monitor.state_dict()

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        super().on_load_checkpoint(checkpoint)
        state = checkpoint.get("blindkit_collapse_monitor")
        if isinstance(state, dict):
            self.monitor.load_state_dict(state)

    def validation_step(self, batch: BlindBatch, batch_idx: int) -> None:
        terms, recon, enc = self.compute_losses(batch, update=False)
        b = batch["image"].shape[0]
        self.log_terms(terms.as_dict(), "val", b)
        self.log_codebooks(enc, "val")
        self._log_blindness(batch, recon[b : 2 * b], enc, b)
        if batch_idx == 0:
            self.log_grid(
                "val/pairs",
                [batch["image"], batch["overlay"], recon[b : 2 * b], recon[:b]],
            )

    def _log_blindness(self, batch: BlindBatch, r_o: Tensor, enc: VQVAE2Encoding, b: int) -> None:
        """PSNR of D(e_c') against x_c inside and outside M, and the latent shift ratio.

        Collapse shows here first: a blind model's PSNR outside M should stay near a
        non-blind model's, while inside M it should rise above it. The PSNRs are
        :class:`~blindkit.evaluation.metrics.MaskedPSNR` on the binarised mask: the mean over
        the epoch's images of the per-image PSNR, images without the region skipped (NaN when
        no image of the epoch had one); the shift ratio is the batch-size-weighted mean of the
        batches' ratios (a batch of one image has none).
        """
        m = (batch["overlay_mask"] > 0.5).float()
        restored = r_o.float().clamp(0, 1)
        for name, metric in (("inside", self.val_psnr_inside), ("outside", self.val_psnr_outside)):
            metric.update(restored, batch["image"], m)
            self.log(f"val/psnr_{name}", metric, on_epoch=True, batch_size=b)
        latent = enc.latent()
        self.val_shift_ratio.update(latent_shift_ratio(latent[:b], latent[b : 2 * b]), b)
        self.log("val/latent_shift_ratio", self.val_shift_ratio, on_epoch=True, batch_size=b)

    def test_step(self, batch: BlindBatch, batch_idx: int) -> None:
        terms, _, _ = self.compute_losses(batch, update=False)
        self.log_terms(terms.as_dict(), "test", batch["image"].shape[0])

    def predict_step(self, batch: dict[str, Tensor], batch_idx: int) -> Any:
        x = batch["overlay"] if "overlay" in batch else batch["image"]
        recon, enc = self.net(x, update=False)
        return {"reconstruction": recon.clamp(0, 1), "latent": enc.latent()}
