"""The two-level hierarchical VQ-VAE (VQ-VAE-2, Razavi et al. 2019) of §III-A.

The bottom grid is the input / 4, the top grid the input / 8. The top code is decoded and
concatenated with the bottom encoder features before the bottom quantiser; the decoder reads
the (upsampled) top and bottom codes concatenated. The paper's latent ``e`` is the top code,
upsampled (nearest) to the bottom grid, concatenated on channels with the bottom code.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from blindkit.models.blocks import Decoder, Encoder
from blindkit.models.quantizer import QuantizerOutput, VectorQuantizerEMA
from blindkit.registry import register

__all__ = ["VQVAE2", "VQVAE2Encoding"]


class VQVAE2Encoding(NamedTuple):
    """The result of :meth:`VQVAE2.encode`.

    Attributes:
        quant_top: ``(B, D, H/8, W/8)`` quantised top map (straight-through).
        quant_bottom: ``(B, D, H/4, W/4)`` quantised bottom map (straight-through).
        pre_top: top encoder output before quantisation.
        pre_bottom: bottom encoder output (conditioned on the top) before quantisation.
        top: the top quantiser's full output (indices, commitment, perplexity, ...).
        bottom: the bottom quantiser's full output.
    """

    quant_top: Tensor
    quant_bottom: Tensor
    pre_top: Tensor
    pre_bottom: Tensor
    top: QuantizerOutput
    bottom: QuantizerOutput

    @property
    def indices_top(self) -> Tensor:
        """``(B, H/8, W/8)`` top code indices."""
        return self.top.indices

    @property
    def indices_bottom(self) -> Tensor:
        """``(B, H/4, W/4)`` bottom code indices."""
        return self.bottom.indices

    @property
    def commitment(self) -> Tensor:
        """Sum of both levels' commitment terms (eq. 1 with the EMA codebook)."""
        return self.top.commitment + self.bottom.commitment

    def latent(self) -> Tensor:
        """The concatenated quantised latent e, ``(B, 2D, H/4, W/4)``."""
        return concat_levels(self.quant_top, self.quant_bottom)

    def pre_latent(self) -> Tensor:
        """The same concatenation of the pre-quantisation maps."""
        return concat_levels(self.pre_top, self.pre_bottom)


def concat_levels(top: Tensor, bottom: Tensor) -> Tensor:
    """Upsample ``top`` (nearest) to ``bottom``'s grid and concatenate on channels."""
    return torch.cat([F.interpolate(top, size=bottom.shape[-2:], mode="nearest"), bottom], 1)


@register("model", "vqvae2")
class VQVAE2(nn.Module):
    """Two-level hierarchical VQ-VAE with EMA codebooks.

    Args:
        in_channels: image channels.
        channels: hidden width of encoders and decoders.
        res_blocks: residual blocks per encoder/decoder.
        res_channels: residual bottleneck width.
        embed_dim: code dimension D of both levels.
        num_codes: codes per level (int) or ``[top, bottom]``.
        decay: EMA decay of both codebooks.
        beta: commitment weight.
        codebook_init: data-dependent initialisation, see :class:`VectorQuantizerEMA`.
        dead_code_threshold: EMA cluster size under which a code is restarted.

    Example:
        >>> net = VQVAE2(channels=32, res_channels=8, embed_dim=16, num_codes=32)
        >>> recon, enc = net(torch.rand(2, 3, 64, 64))
        >>> recon.shape, net.latent(torch.rand(2, 3, 64, 64)).shape
        (torch.Size([2, 3, 64, 64]), torch.Size([2, 32, 16, 16]))
    """

    def __init__(
        self,
        in_channels: int = 3,
        channels: int = 128,
        res_blocks: int = 2,
        res_channels: int = 32,
        embed_dim: int = 64,
        num_codes: int | list[int] = 512,
        decay: float = 0.99,
        beta: float = 0.25,
        codebook_init: str = "kmeans",
        dead_code_threshold: float = 1.0,
    ) -> None:
        super().__init__()
        codes = [num_codes, num_codes] if isinstance(num_codes, int) else list(num_codes)
        if len(codes) != 2:
            raise ValueError(f"num_codes must be an int or [top, bottom], got {num_codes}")
        self._config: dict[str, Any] = dict(
            in_channels=in_channels,
            channels=channels,
            res_blocks=res_blocks,
            res_channels=res_channels,
            embed_dim=embed_dim,
            num_codes=num_codes,
            decay=decay,
            beta=beta,
            codebook_init=codebook_init,
            dead_code_threshold=dead_code_threshold,
        )
        self.in_channels, self.embed_dim = in_channels, embed_dim
        qargs: dict[str, Any] = dict(
            decay=decay, beta=beta, init=codebook_init, dead_code_threshold=dead_code_threshold
        )
        self.enc_b = Encoder(in_channels, channels, res_blocks, res_channels, stride=4)
        self.enc_t = Encoder(channels, channels, res_blocks, res_channels, stride=2)
        self.quantize_conv_t = nn.Conv2d(channels, embed_dim, 1)
        self.quantize_t = VectorQuantizerEMA(codes[0], embed_dim, **qargs)
        self.dec_t = Decoder(embed_dim, embed_dim, channels, res_blocks, res_channels, stride=2)
        self.quantize_conv_b = nn.Conv2d(embed_dim + channels, embed_dim, 1)
        self.quantize_b = VectorQuantizerEMA(codes[1], embed_dim, **qargs)
        self.upsample_t = nn.ConvTranspose2d(embed_dim, embed_dim, 4, stride=2, padding=1)
        self.dec = Decoder(2 * embed_dim, in_channels, channels, res_blocks, res_channels, 4)

    @property
    def config(self) -> dict[str, Any]:
        """The constructor arguments, plain types only (saved in checkpoints)."""
        return dict(self._config)

    @property
    def latent_channels(self) -> int:
        """Channels of the concatenated latent e (``2 * embed_dim``)."""
        return 2 * self.embed_dim

    def _check_input(self, x: Tensor) -> None:
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(
                f"VQVAE2 expects (B, {self.in_channels}, H, W) images, got {tuple(x.shape)}"
            )
        if x.shape[-1] % 8 or x.shape[-2] % 8:
            raise ValueError(
                f"VQVAE2 needs H and W divisible by 8 (top grid = input/8), got {tuple(x.shape[-2:])}"
            )

    def encode(
        self, x: Tensor, update: bool | None = None, update_mask: Tensor | None = None
    ) -> VQVAE2Encoding:
        """Encode and quantise both levels.

        Args:
            x: ``(B, C, H, W)`` images, H and W divisible by 8.
            update: update the EMA codebooks (default: when training).
            update_mask: ``(B,)`` bool, samples that feed the EMA update.
        """
        self._check_input(x)
        h_b = self.enc_b(x)
        h_t = self.enc_t(h_b)
        pre_t = self.quantize_conv_t(h_t)
        out_t = self.quantize_t(pre_t, update, update_mask)
        dec_t = self.dec_t(out_t.quantized)
        pre_b = self.quantize_conv_b(torch.cat([dec_t, h_b], 1))
        out_b = self.quantize_b(pre_b, update, update_mask)
        return VQVAE2Encoding(out_t.quantized, out_b.quantized, pre_t, pre_b, out_t, out_b)

    def decode(self, quant_top: Tensor, quant_bottom: Tensor) -> Tensor:
        """Decode quantised top and bottom maps to an image."""
        return self.dec(torch.cat([self.upsample_t(quant_top), quant_bottom], 1))

    def decode_codes(self, indices_top: Tensor, indices_bottom: Tensor) -> Tensor:
        """Decode from code indices (``(B, H/8, W/8)`` and ``(B, H/4, W/4)``)."""
        return self.decode(
            self.quantize_t.lookup(indices_top), self.quantize_b.lookup(indices_bottom)
        )

    def latent(self, x: Tensor) -> Tensor:
        """The paper's concatenated latent e for ``x``, without updating the codebooks."""
        return self.encode(x, update=False).latent()

    def forward(
        self, x: Tensor, update: bool | None = None, update_mask: Tensor | None = None
    ) -> tuple[Tensor, VQVAE2Encoding]:
        """Reconstruct ``x``; returns ``(reconstruction, encoding)``."""
        enc = self.encode(x, update, update_mask)
        return self.decode(enc.quant_top, enc.quant_bottom), enc


class LatentEncoder(nn.Module):
    """``x -> e``: the encoder half of a :class:`VQVAE2`, for downstream heads and export."""

    def __init__(self, net: VQVAE2) -> None:
        super().__init__()
        self.net = net

    @property
    def latent_channels(self) -> int:
        """Channels of the latent."""
        return self.net.latent_channels

    def forward(self, x: Tensor) -> Tensor:
        return self.net.latent(x)
