"""Train-time augmentation of the batch on the device (kornia ``AugmentationSequential``).

Applied in the datamodule's ``on_after_batch_transfer`` to the backgrounds x_c *before* the
overlay (so x_c and x_c' still differ only by the pasted objects) and, jointly, to natural
images and their class masks (geometric transforms reach the masks with nearest-neighbour
sampling; colour jitter reaches only the images).
"""

from __future__ import annotations

import kornia.augmentation as K
from torch import Tensor, nn

__all__ = ["TrainAugmentation", "random_affine"]


def random_affine(
    degrees: float, translate: float, scale: tuple[float, float], p: float
) -> K.RandomAffine:
    """Kornia's ``RandomAffine`` as blindkit's augmentations use it (reflected borders).

    Args:
        degrees: rotations drawn in ``[-degrees, degrees]``.
        translate: largest shift, the same fraction of the image side on both axes.
        scale: zoom range.
        p: probability of the warp per image.
    """
    return K.RandomAffine(
        degrees=degrees,
        translate=(translate, translate),
        scale=(float(scale[0]), float(scale[1])),
        padding_mode="reflection",
        p=p,
    )


class TrainAugmentation(nn.Module):
    """Geometric and photometric augmentation of images and their masks.

    Args:
        hflip: probability of a horizontal flip.
        rotation: rotations drawn in ``[-rotation, rotation]`` degrees.
        scale: zoom range of the random affine transform.
        translate: largest shift as a fraction of the image side.
        p_affine: probability of the random affine transform.
        brightness: colour-jitter brightness (kornia ``ColorJitter``).
        contrast: colour-jitter contrast.
        saturation: colour-jitter saturation.
        hue: colour-jitter hue (<= 0.5).
        p_color: probability of the colour jitter.
    """

    def __init__(
        self,
        hflip: float = 0.5,
        rotation: float = 5.0,
        scale: tuple[float, float] = (0.9, 1.1),
        translate: float = 0.05,
        p_affine: float = 0.5,
        brightness: float = 0.15,
        contrast: float = 0.15,
        saturation: float = 0.15,
        hue: float = 0.02,
        p_color: float = 0.5,
    ) -> None:
        super().__init__()
        self.seq = K.AugmentationSequential(
            K.RandomHorizontalFlip(p=hflip),
            random_affine(rotation, translate, scale, p_affine),
            K.ColorJitter(brightness, contrast, saturation, hue, p=p_color),
            data_keys=["input", "mask"],
        )

    def forward(self, image: Tensor, mask: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
        """Augment ``(B, 3, H, W)`` images and, with the same draw, ``(B, 1, H, W)`` masks."""
        if image.shape[0] == 0:
            return image, mask
        if mask is None:
            return self.seq(image, data_keys=["input"]).clamp(0, 1), None
        out, m = self.seq(image, mask)
        return out.clamp(0, 1), m
