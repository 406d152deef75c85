"""Pure ``nn.Module`` descriptor heads: a latent map to one L2-normalised place descriptor."""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["DescriptorHead", "PooledLatent"]


class DescriptorHead(nn.Module):
    """A 1x1 convolution, grid pooling and a linear layer, L2-normalised.

    The pooling keeps a coarse grid (``pool x pool``) so the descriptor says *where* the
    structures of the view are, not only which.

    Args:
        in_channels: channels of the latent e.
        dim: descriptor length.
        channels: width of the 1x1 convolution.
        pool: side of the adaptive average pooling grid.

    Example:
        >>> import torch
        >>> DescriptorHead(16, dim=8, channels=8)(torch.rand(2, 16, 8, 8)).norm(dim=1)
        tensor([1.0000, 1.0000], grad_fn=<LinalgVectorNormBackward0>)
    """

    def __init__(self, in_channels: int, dim: int = 128, channels: int = 64, pool: int = 4) -> None:
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(in_channels, channels, 1, bias=False),
            nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
            nn.AdaptiveAvgPool2d(pool),
            nn.Flatten(),
        )
        self.proj = nn.Linear(channels * pool * pool, dim)

    def forward(self, e: Tensor) -> Tensor:
        return F.normalize(self.proj(self.features(e)), dim=1)


class PooledLatent(nn.Module):
    """The latent itself, average-pooled to a grid and L2-normalised: no parameters.

    The training-free baseline: retrieval on the raw latent. Use it with ``blindkit
    validate`` (there is nothing to train).

    Args:
        pool: side of the pooling grid.
    """

    def __init__(self, pool: int = 4) -> None:
        super().__init__()
        self.pool = nn.AdaptiveAvgPool2d(pool)

    def forward(self, e: Tensor) -> Tensor:
        return F.normalize(self.pool(e).flatten(1), dim=1)
