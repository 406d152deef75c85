"""Pure ``nn.Module`` pose networks: heads on a latent map, and a ResNet-style backbone."""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

__all__ = ["PoseHead", "ResNetBackbone", "ResidualPoseHead"]


class PoseHead(nn.Module):
    """Regress a pose from a feature map: convolutions, pooling, fully connected layers.

    Outputs a translation (3) and a log-quaternion (3), and with ``storeys > 0`` also one
    logit per storey (the storey term of :class:`~blindkit.downstream.PoseRegressionTask`).
    Dropout acts only in training mode.

    Args:
        in_channels: channels of the input map (the latent e).
        channels: width of the convolutions.
        convs: number of 3x3 convolution + BatchNorm + ReLU blocks (0: none).
        pool: side of the adaptive average pooling grid (1: global pooling); a grid keeps
            *where* structures are, which a pose needs.
        hidden: width of the hidden fully connected layer.
        dropout: dropout probability before the output layer.
        storeys: storey logits to output beside the pose (0: none, the paper's head).

    Example:
        >>> import torch
        >>> t, logq = PoseHead(16, channels=8, hidden=16)(torch.rand(2, 16, 8, 8))
        >>> t.shape, logq.shape
        (torch.Size([2, 3]), torch.Size([2, 3]))
    """

    def __init__(
        self,
        in_channels: int,
        channels: int = 128,
        convs: int = 2,
        pool: int = 4,
        hidden: int = 512,
        dropout: float = 0.3,
        storeys: int = 0,
    ) -> None:
        super().__init__()
        if storeys < 0 or storeys == 1:
            raise ValueError(f"storeys must be 0 (no storey logits) or >= 2, got {storeys}")
        self.storeys = storeys
        layers: list[nn.Module] = []
        c = in_channels
        for i in range(convs):
            layers += [
                nn.Conv2d(c, channels, 3, stride=2 if i == convs - 1 else 1, padding=1, bias=False),
                nn.BatchNorm2d(channels),
                nn.ReLU(inplace=True),
            ]
            c = channels
        layers.append(nn.AdaptiveAvgPool2d(pool))
        self.features = nn.Sequential(*layers)
        self.fc = nn.Sequential(
            nn.Flatten(),
            nn.Linear(c * pool * pool, hidden),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
        )
        self.out = nn.Linear(hidden, 6 + storeys)

    def forward(self, e: Tensor) -> tuple[Tensor, ...]:
        """``(t, logq)``, or ``(t, logq, storey_logits)`` with ``storeys > 0``."""
        y = self.out(self.fc(self.features(e)))
        if self.storeys:
            return y[:, :3], y[:, 3:6], y[:, 6:]
        return y[:, :3], y[:, 3:6]


class _BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)
        self.skip: nn.Module = nn.Identity()
        if stride != 1 or cin != cout:
            self.skip = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout)
            )

    def forward(self, x: Tensor) -> Tensor:
        y = self.relu(self.bn1(self.conv1(x)))
        return self.relu(self.bn2(self.conv2(y)) + self.skip(x))


class ResNetBackbone(nn.Module):
    """A small ResNet (basic blocks) from images to a feature map, PoseNet's encoder.

    Args:
        in_channels: image channels.
        widths: channels of the four stages.
        blocks: basic blocks per stage.
        stem_stride: stride of the 3x3 stem (2 halves the input before the stages).

    The output stride is ``stem_stride * 8``; :attr:`out_channels` is ``widths[-1]``.
    """

    def __init__(
        self,
        in_channels: int = 3,
        widths: Sequence[int] = (32, 64, 128, 256),
        blocks: Sequence[int] = (2, 2, 2, 2),
        stem_stride: int = 2,
    ) -> None:
        super().__init__()
        if len(widths) != len(blocks) or not widths:
            raise ValueError(
                f"widths {list(widths)} and blocks {list(blocks)} must have one entry per stage"
            )
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, widths[0], 3, stem_stride, 1, bias=False),
            nn.BatchNorm2d(widths[0]),
            nn.ReLU(inplace=True),
        )
        stages: list[nn.Module] = []
        c = widths[0]
        for i, (w, n) in enumerate(zip(widths, blocks, strict=True)):
            for j in range(n):
                stages.append(_BasicBlock(c, w, 2 if (j == 0 and i > 0) else 1))
                c = w
        self.stages = nn.Sequential(*stages)
        self.out_channels = c

    @property
    def latent_channels(self) -> int:
        """Channels of the output map (the name :class:`DownstreamTask` looks for)."""
        return self.out_channels

    def forward(self, x: Tensor) -> Tensor:
        return self.stages(self.stem(x))


class ResidualPoseHead(nn.Module):
    """A pose head with residual stages: a small ResNet on the latent map, then a regressor.

    The stages are :class:`ResNetBackbone`'s (a 3x3 stem at stride 1, then ``blocks`` basic
    blocks per stage, every stage after the first halving the map); the regressor is a
    :class:`PoseHead` without convolutions (pooling, one hidden layer), as PoseNet's. On the
    car park's frozen VQ-VAE-2 latents, the two plain convolutions of :class:`PoseHead`
    underfit: 2.9 m median on their own training frames, against 1.7 m for this head with
    the same data, augmentation and epochs (``docs/localisation.md``).

    Args:
        in_channels: channels of the input map (the latent e).
        widths: channels of the stages.
        blocks: basic blocks per stage.
        pool: side of the adaptive average pooling grid before the regressor (1: global).
        hidden: width of the regressor's hidden layer.
        dropout: dropout probability before the output layer.
        storeys: storey logits to output beside the pose (0: none).

    Example:
        >>> import torch
        >>> head = ResidualPoseHead(16, widths=(8, 16), hidden=16, storeys=3)
        >>> [o.shape[1] for o in head(torch.rand(2, 16, 8, 8))]
        [3, 3, 3]
    """

    def __init__(
        self,
        in_channels: int,
        widths: Sequence[int] = (64, 128),
        blocks: int = 2,
        pool: int = 1,
        hidden: int = 256,
        dropout: float = 0.5,
        storeys: int = 0,
    ) -> None:
        super().__init__()
        if blocks < 1:
            raise ValueError(f"blocks must be >= 1, got {blocks}")
        self.trunk = ResNetBackbone(in_channels, widths, [blocks] * len(widths), stem_stride=1)
        self.regressor = PoseHead(
            self.trunk.out_channels,
            convs=0,
            pool=pool,
            hidden=hidden,
            dropout=dropout,
            storeys=storeys,
        )
        self.storeys = storeys

    def forward(self, e: Tensor) -> tuple[Tensor, ...]:
        """``(t, logq)``, or ``(t, logq, storey_logits)`` with ``storeys > 0``."""
        return self.regressor(self.trunk(e))
