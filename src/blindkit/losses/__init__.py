"""The training objective of §III-A, one function per equation of the paper."""

from blindkit.losses.blindness import (
    BlindLossTerms,
    clean_first_reconstruction_loss,
    code_agreement_loss,
    masked_mse,
    masked_reconstruction_loss,
    quantization_loss,
    siamese_latent_loss,
    siamese_loss,
    siamese_reconstruction_loss,
    total_loss,
    vq_loss,
)

__all__ = [
    "BlindLossTerms",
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
