"""Loss terms of the neural-blindness objective (§III-A, eqs. 1-8).

Reconstruction terms are mean squared errors **normalised by the area that counts**: the
sum of squared errors over the weighted pixels divided by the total weight times the
channels. A term's scale then does not drift with object size, so ``gamma_o`` and ``omega``
mean the same for a small fork as for a large bus. An all-zero weight gives a zero loss (no
pixel counts), not a NaN.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import torch
from torch import Tensor

from blindkit.models.vqvae2 import VQVAE2Encoding

__all__ = [
    "BlindLossTerms",
    "LossTerms",
    "VQLossTerms",
    "clean_first_reconstruction_loss",
    "code_agreement_loss",
    "masked_mse",
    "masked_reconstruction_loss",
    "quantization_loss",
    "siamese_latent_loss",
    "siamese_loss",
    "siamese_reconstruction_loss",
    "total_loss",
    "vq_loss",
]


def masked_mse(target: Tensor, pred: Tensor, weight: Tensor) -> Tensor:
    """``sum(w * (target - pred)^2) / (sum(w) * C)``; zero when ``w`` is all zero.

    Args:
        target: ``(B, C, H, W)``.
        pred: ``(B, C, H, W)``.
        weight: ``(B, 1, H, W)`` per-pixel weight in ``[0, 1]``.
    """
    w = weight.float()
    sq = _sq_err(target, pred) * w
    return sq.sum() / (w.sum() * target.shape[1]).clamp_min(1e-8)


def _sq_err(a: Tensor, b: Tensor) -> Tensor:
    """``(a - b)^2`` in fp32; a bf16 / fp16 operand is promoted inside the subtraction.

    The same values as casting both first, without an fp32 copy of the low-precision tensor
    (a full-size pass in every bf16 step).
    """
    if a.dtype == torch.float32 and b.dtype in (torch.bfloat16, torch.float16):
        return (a - b).pow(2)
    if b.dtype == torch.float32 and a.dtype in (torch.bfloat16, torch.float16):
        return (a - b).pow(2)
    return (a.float() - b.float()).pow(2)


def quantization_loss(encoding: VQVAE2Encoding) -> Tensor:
    """L_q, eq. (1), with the EMA codebook: the commitment ``beta ||sg[e] - E(x)||^2``.

    The codebook term of eq. (1) is replaced by the EMA update in
    :class:`~blindkit.models.VectorQuantizerEMA`, as in van den Oord et al.; what remains
    to back-propagate is the commitment term, summed over the top and bottom levels.
    """
    return encoding.commitment


def masked_reconstruction_loss(x: Tensor, recon: Tensor, mask: Tensor) -> Tensor:
    """L_r(x_c', e_c'), eq. (3): ``||(x_c' - D(e_c')) ⊙ (1 - M)||_2``, area-normalised.

    No reward for reconstructing the class: pixels inside M send no gradient. With an
    empty mask this is the plain reconstruction loss of eq. (2).
    """
    return masked_mse(x, recon, 1.0 - mask)


def clean_first_reconstruction_loss(x: Tensor, recon: Tensor, n_clean: int, mask: Tensor) -> Tensor:
    """L_r of eq. (3) over a batch whose first ``n_clean`` samples have empty masks.

    Equal to ``masked_reconstruction_loss(x, recon, cat([zeros, mask]))`` (one area-normalised
    term), without building, concatenating and multiplying the all-zero masks of the clean
    samples: their squared errors are summed as they are.

    Args:
        x: ``(B, C, H, W)`` targets, clean samples first.
        recon: ``(B, C, H, W)`` reconstructions.
        n_clean: how many leading samples have an empty mask.
        mask: ``(B - n_clean, 1, H, W)`` masks M of the remaining samples.
    """
    sq = _sq_err(x, recon)
    keep = 1.0 - mask.float()
    num = sq[:n_clean].sum() + (sq[n_clean:] * keep).sum()
    area = (keep.sum() + float(n_clean * x.shape[2] * x.shape[3])) * x.shape[1]
    return num / area.clamp_min(1e-8)


def vq_loss(l_r: Tensor, l_q: Tensor, gamma_q: float) -> Tensor:
    """L_VQ, eq. (4): ``L_r + gamma_q * L_q``."""
    return l_r + gamma_q * l_q


def siamese_latent_loss(e_overlay: Tensor, e_clean: Tensor) -> Tensor:
    """L_l, eq. (5): ``||e_c' - e_c||_1``, the mean absolute difference of the latents."""
    return (e_overlay.float() - e_clean.float()).abs().mean()


def code_agreement_loss(pre_overlay: Tensor, code_clean: Tensor) -> Tensor:
    """L_l of eq. (5) in a form whose gradient vanishes where the codes agree (a departure).

    ``mean ||E(x_c') - sg[e_c]||^2``: the overlaid arm's *pre-quantisation* vectors are
    pulled onto the *codes* the clean arm chose, a commitment term whose target is the other
    arm's code. Once every vector quantises to the clean code, eq. (5) is zero too.

    Why not eq. (5) as written: ``||e_c' - e_c||_1`` on quantised latents reaches the encoder
    only through the straight-through estimator, whose gradient ``sign(e_c' - e_c)`` has the
    same size however close ``E(x_c')`` already is, points by the overlaid *code* rather than
    the encoder output, and never vanishes where the codes cannot agree (inside M the clean
    content is unseen). Here the gradient is proportional to the distance from the clean code.
    Its scale follows the latent's; pair it with ``BlindTask(balance="gradnorm")``.

    Args:
        pre_overlay: ``(B, D, h, w)`` pre-quantisation map of x_c' at one level.
        code_clean: ``(B, D, h, w)`` quantised map of x_c at the same level (detached here).
    """
    return (pre_overlay.float() - code_clean.detach().float()).pow(2).mean()


def siamese_reconstruction_loss(
    x_clean: Tensor, recon_overlay: Tensor, mask: Tensor, area: str = "mask"
) -> Tensor:
    """L_o, eq. (6): ``||(x_c - D(e_c')) ⊙ M||_2``, as a mean squared error.

    The decoded overlaid image must look like the clean one inside M: the class is not
    reconstructed. Pixels outside M send no gradient.

    Args:
        x_clean: ``(B, C, H, W)`` x_c.
        recon_overlay: ``(B, C, H, W)`` D(e_c').
        mask: ``(B, 1, H, W)`` M.
        area: what the squared error is divided by. ``"mask"``: the mask's area, a per-pixel
            mean inside M whatever the object's size. ``"image"``: the images' area, so a pixel
            inside M weighs what a pixel of L_r weighs (eq. 6 is an unnormalised norm, like
            eq. 3; this keeps their ratio). With ``"mask"`` a 10 % object gives each of its
            pixels about twenty times the weight of a reconstructed pixel, and the clean
            content behind the object cannot be known: see ``docs/blindness.md``.
    """
    if area == "mask":
        return masked_mse(x_clean, recon_overlay, mask)
    if area == "image":
        sq = _sq_err(x_clean, recon_overlay) * mask.float()
        return sq.sum() / float(x_clean[:, :1].numel() * x_clean.shape[1])
    raise ValueError(f"area must be 'mask' or 'image', got {area!r}")


def siamese_loss(l_l: Tensor, l_o: Tensor, gamma_o: float) -> Tensor:
    """L_S, eq. (7): ``L_l + gamma_o * L_o``."""
    return l_l + gamma_o * l_o


def total_loss(l_vq: Tensor, l_s: Tensor, omega: float) -> Tensor:
    """L, eq. (8): ``L_VQ + omega * L_S``."""
    return l_vq + omega * l_s


class LossTerms(Protocol):
    """What every task's ``compute_losses`` returns first: a NamedTuple of loss terms.

    ``total`` is the loss back-propagated; :meth:`as_dict` names every term for logging
    (``"loss"`` for the total) and for the non-finite guard.
    """

    @property
    def total(self) -> Tensor:
        """The loss that is back-propagated."""
        ...

    def as_dict(self) -> dict[str, Tensor]:
        """``{"loss": total, ...}`` with log-friendly names."""
        ...


class VQLossTerms(NamedTuple):
    """The terms of plain VQ-VAE-2 training: L_VQ (eq. 4) = L_r (eq. 2) + gamma_q L_q (eq. 1)."""

    total: Tensor
    recon: Tensor
    quant: Tensor

    def as_dict(self) -> dict[str, Tensor]:
        """``{"loss": total, "loss_r": recon, "loss_q": quant}``."""
        return {"loss": self.total, "loss_r": self.recon, "loss_q": self.quant}


class BlindLossTerms(NamedTuple):
    """Every term of the objective for one step, for logging and the non-finite guard."""

    total: Tensor
    vq: Tensor
    recon: Tensor
    quant: Tensor
    siamese: Tensor
    latent: Tensor
    siamese_recon: Tensor

    @property
    def overlay_recon(self) -> Tensor:
        """Deprecated name of :attr:`siamese_recon` (L_o, eq. 6); "overlay" names O only."""
        return self.siamese_recon

    def as_dict(self) -> dict[str, Tensor]:
        """``{"loss": total, "loss_vq": ..., ...}`` with log-friendly names."""
        return {
            "loss": self.total,
            "loss_vq": self.vq,
            "loss_r": self.recon,
            "loss_q": self.quant,
            "loss_s": self.siamese,
            "loss_l": self.latent,
            "loss_o": self.siamese_recon,
        }
