"""The data side's own exception types: each message names the file, key or id at fault."""

from __future__ import annotations

from blindkit.errors import BlindkitError

__all__ = [
    "AnnotationError",
    "BadImageError",
    "ClassSetError",
    "DataError",
    "EmptySplitError",
    "ImageLimitError",
    "MaskError",
    "OverlaySetError",
]


class DataError(BlindkitError, ValueError):
    """Base of every data error in blindkit (a ``ValueError``, so argparse-style callers cope)."""


class BadImageError(DataError):
    """An image file is missing, unreadable, or of an unsupported layout."""


class ImageLimitError(BadImageError):
    """The image pixel limit (``BLINDKIT_MAX_IMAGE_PIXELS``) is set to a value it cannot be.

    No sample's fault: the file sources check it when they scan, before any image is read, so
    ``on_bad_sample: skip`` never skips images over it.
    """


class MaskError(DataError):
    """A mask file is missing, unreadable, or does not match its image."""


class AnnotationError(DataError):
    """An annotation file is malformed: bad JSON, missing keys, unknown ids, bad geometry."""


class ClassSetError(DataError):
    """A class set names classes the dataset does not have."""


class EmptySplitError(DataError):
    """A split (Z_c, Z_c', cut-outs) came out empty, e.g. a class set that matches no image."""


class OverlaySetError(DataError):
    """A fixed evaluation overlay set folder is malformed; the message names the file."""
