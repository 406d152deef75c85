"""blindkit: train neural encoders that cannot represent chosen object classes.

The method is *Neural Blindness* (a Siamese two-level VQ-VAE-2 trained on image pairs that
differ only by pasted objects of the target classes). See ``docs/concepts.md``.
"""

import blindkit.components  # noqa: F401  (registers the built-ins, last)
from blindkit.batch import BlindBatch
from blindkit.models import VQVAE2, VectorQuantizerEMA
from blindkit.registry import REGISTRY, get, list_components, load_plugins, register
from blindkit.tasks import BlindTask, VQVAETask

__version__ = "0.1.0"

__all__ = [
    "REGISTRY",
    "VQVAE2",
    "BlindBatch",
    "BlindTask",
    "VQVAETask",
    "VectorQuantizerEMA",
    "__version__",
    "get",
    "list_components",
    "load_plugins",
    "register",
]
