"""blindkit-segmasks: class masks from a segmentation callable, for images without annotations.

Importing this package registers, through :func:`blindkit.registry.register`, the
``mask_provider`` ``segmenter-masks`` (:class:`SegmenterMasks`). :class:`ColourRange` is an
example :class:`Segmenter`; any function ``image -> mask`` works as well.
"""

from blindkit_segmasks.segmenters import ColourRange, Segmenter
from blindkit_segmasks.source import SegmenterMasks

__all__ = ["ColourRange", "Segmenter", "SegmenterMasks"]
