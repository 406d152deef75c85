"""Segmenters: callables from an image to a mask of one class.

A segmenter is anything with ``__call__(image) -> mask``: ``image`` is ``(3, H, W)`` float
RGB in ``[0, 1]``; the mask is ``(H, W)`` or ``(1, H, W)``, bool or float (a probability,
thresholded by the mask provider). A plain function named by its import path works in a
recipe (``segmenter: my_package.segment_glasses``); a class deriving from :class:`Segmenter`
may be configured with ``class_path`` and ``init_args``, as :class:`ColourRange` is.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch
from torch import Tensor

__all__ = ["ColourRange", "Segmenter"]


class Segmenter(ABC):
    """Base of configurable segmenters (a plain function needs no base)."""

    @abstractmethod
    def __call__(self, image: Tensor) -> Tensor:
        """``(H, W)`` or ``(1, H, W)`` mask of the class in a ``(3, H, W)`` image."""


class ColourRange(Segmenter):
    """Pixels whose RGB lies inside a box.

    For a class of known colour (high-visibility vests, traffic cones), chroma-keyed props,
    or a class in rendered or generated data.

    Args:
        lower: smallest R, G, B (``[0, 1]``).
        upper: largest R, G, B.

    Example:
        >>> import torch
        >>> image = torch.zeros(3, 2, 2); image[0, 0, 0] = 1.0
        >>> ColourRange([0.8, 0.0, 0.0], [1.0, 0.2, 0.2])(image).int().tolist()
        [[1, 0], [0, 0]]
    """

    def __init__(self, lower: list[float], upper: list[float]) -> None:
        if (
            len(lower) != 3
            or len(upper) != 3
            or any(a > b for a, b in zip(lower, upper, strict=True))
        ):
            raise ValueError(
                f"lower and upper must be 3 values with lower <= upper, got {lower}, {upper}"
            )
        self.lower, self.upper = list(lower), list(upper)

    def __repr__(self) -> str:
        return f"ColourRange(lower={self.lower}, upper={self.upper})"

    def __call__(self, image: Tensor) -> Tensor:
        lo = torch.tensor(self.lower, dtype=image.dtype).view(3, 1, 1)
        hi = torch.tensor(self.upper, dtype=image.dtype).view(3, 1, 1)
        return ((image >= lo) & (image <= hi)).all(0)
