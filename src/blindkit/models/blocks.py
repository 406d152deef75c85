"""Convolutional building blocks of VQ-VAE-2: residual stacks, strided encoders, decoders."""

from __future__ import annotations

from torch import Tensor, nn

__all__ = ["Decoder", "Encoder", "ResBlock"]


class ResBlock(nn.Module):
    """``x + conv1x1(relu(conv3x3(relu(x))))``, the VQ-VAE-2 residual block.

    Args:
        channels: input and output channels.
        res_channels: width of the bottleneck.
    """

    def __init__(self, channels: int, res_channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.ReLU(),
            nn.Conv2d(channels, res_channels, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(res_channels, channels, 1),
        )

    def forward(self, x: Tensor) -> Tensor:
        return x + self.body(x)


class Encoder(nn.Module):
    """Strided encoder: downsamples by ``stride`` (2 or 4) then a residual stack.

    Args:
        in_channels: input channels.
        channels: output channels.
        res_blocks: number of residual blocks.
        res_channels: residual bottleneck width.
        stride: 2 or 4.
    """

    def __init__(
        self, in_channels: int, channels: int, res_blocks: int, res_channels: int, stride: int
    ) -> None:
        super().__init__()
        half = max(channels // 2, 1)
        layers: list[nn.Module]
        if stride == 4:
            layers = [
                nn.Conv2d(in_channels, half, 4, stride=2, padding=1),
                nn.ReLU(inplace=True),
                nn.Conv2d(half, channels, 4, stride=2, padding=1),
                nn.ReLU(inplace=True),
                nn.Conv2d(channels, channels, 3, padding=1),
            ]
        elif stride == 2:
            layers = [
                nn.Conv2d(in_channels, half, 4, stride=2, padding=1),
                nn.ReLU(inplace=True),
                nn.Conv2d(half, channels, 3, padding=1),
            ]
        else:
            raise ValueError(f"Encoder stride must be 2 or 4, got {stride}")
        layers += [ResBlock(channels, res_channels) for _ in range(res_blocks)]
        layers.append(nn.ReLU(inplace=True))
        self.net = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


class Decoder(nn.Module):
    """Decoder: a 3x3 conv, a residual stack, then transposed convs upsampling by ``stride``.

    Args:
        in_channels: input channels.
        out_channels: output channels.
        channels: hidden width.
        res_blocks: number of residual blocks.
        res_channels: residual bottleneck width.
        stride: 2 or 4.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        channels: int,
        res_blocks: int,
        res_channels: int,
        stride: int,
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.Conv2d(in_channels, channels, 3, padding=1)]
        layers += [ResBlock(channels, res_channels) for _ in range(res_blocks)]
        layers.append(nn.ReLU(inplace=True))
        half = max(channels // 2, 1)
        if stride == 4:
            layers += [
                nn.ConvTranspose2d(channels, half, 4, stride=2, padding=1),
                nn.ReLU(inplace=True),
                nn.ConvTranspose2d(half, out_channels, 4, stride=2, padding=1),
            ]
        elif stride == 2:
            layers.append(nn.ConvTranspose2d(channels, out_channels, 4, stride=2, padding=1))
        else:
            raise ValueError(f"Decoder stride must be 2 or 4, got {stride}")
        self.net = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)
