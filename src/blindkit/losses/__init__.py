"""The training objective of §III-A, one function per equation of the paper.

Everything is defined in :mod:`blindkit.losses.blindness`; its public names are re-exported
here unchanged (``blindkit.losses.vq_loss`` is ``blindkit.losses.blindness.vq_loss``).
"""

from blindkit.losses import blindness
from blindkit.losses.blindness import *  # noqa: F403  (exactly blindness.__all__)

__all__ = list(blindness.__all__)
