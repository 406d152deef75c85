"""Train-time augmentation of a pose batch on the device (kornia), pose-preserving only.

A pose regressor trained on a few hundred frames of one drive memorises them: on the car-park
simulator PoseNet fitted its training frames' height to 0.8 m and the storey of 86 % of them,
and placed the frames of a re-drive of the same day on the right storey 21 % of the time
(chance). Small shifts, zooms and rotations of the image (a camera a little off the training
route) and, optionally, a mild colour jitter break that memorisation. No flips: a mirrored
image is another pose.
"""

from __future__ import annotations

import kornia.augmentation as K
from torch import Tensor, nn

from blindkit.data.augment import random_affine

__all__ = ["PoseAugmentation"]


class PoseAugmentation(nn.Module):
    """Small random affine warps (and optional colour jitter) of ``(B, 3, H, W)`` images.

    Args:
        degrees: rotations drawn in ``[-degrees, degrees]``.
        translate: largest shift as a fraction of the image side.
        scale: zoom range.
        p_affine: probability of the affine warp per image.
        color: colour-jitter strength (brightness, contrast, saturation; 0: off). The hue is
            never jittered: colour-coded storeys are a cue.
        p_color: probability of the colour jitter per image.

    Example:
        >>> import torch
        >>> PoseAugmentation()(torch.rand(2, 3, 32, 32)).shape
        torch.Size([2, 3, 32, 32])
    """

    def __init__(
        self,
        degrees: float = 2.0,
        translate: float = 0.04,
        scale: tuple[float, float] = (0.95, 1.05),
        p_affine: float = 0.8,
        color: float = 0.0,
        p_color: float = 0.8,
    ) -> None:
        super().__init__()
        if not 0.0 <= translate < 0.5:
            raise ValueError(f"translate must be in [0, 0.5), got {translate}")
        if scale[0] <= 0 or scale[0] > scale[1]:
            raise ValueError(f"scale must be an increasing pair of positive zooms, got {scale}")
        augs: list[K.AugmentationBase2D] = [random_affine(degrees, translate, scale, p_affine)]
        if color > 0:
            augs.append(K.ColorJitter(color, color, color, 0.0, p=p_color))
        self.seq = K.AugmentationSequential(*augs)

    def forward(self, images: Tensor) -> Tensor:
        out = self.seq(images)
        return out if isinstance(out, Tensor) else out[0]
