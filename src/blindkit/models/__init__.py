"""Pure ``nn.Module``s: they know nothing of Lightning, so they export and are reused."""

from blindkit.models.blocks import Decoder, Encoder, ResBlock
from blindkit.models.quantizer import QuantizerOutput, VectorQuantizerEMA
from blindkit.models.vqvae2 import VQVAE2, LatentEncoder, VQVAE2Encoding, concat_levels

__all__ = [
    "VQVAE2",
    "Decoder",
    "Encoder",
    "LatentEncoder",
    "QuantizerOutput",
    "ResBlock",
    "VQVAE2Encoding",
    "VectorQuantizerEMA",
    "concat_levels",
]
