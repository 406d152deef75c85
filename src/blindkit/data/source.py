"""What every source of images, masks and cut-outs provides, and the bad-sample policy.

A :class:`Source` is scanned once against a :class:`~blindkit.data.class_sets.ClassSet` and
answers with a :class:`SourceIndex`: the backgrounds Z_c (images without the classes), the
natural images Z_c' (images with them, which have class masks) and the objects of Z_c' that may
be cut out. Sources then load single images, class masks and objects on demand (in DataLoader
workers, so they hold plain picklable data only).

Two registry kinds share this interface: ``overlay_source`` (annotations, cut-out and image
folders) and ``mask_provider`` (images whose class masks come as mask files).
"""

from __future__ import annotations

import hashlib
import os
import warnings
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from torch import Tensor

from blindkit.data.class_sets import ClassSet
from blindkit.data.errors import BadImageError, DataError, MaskError
from blindkit.data.io import read_image
from blindkit.files import key_bytes
from blindkit.registry import REGISTRY

__all__ = [
    "BadSampleLog",
    "HeldOutSplit",
    "ImageRef",
    "ObjectRef",
    "OnBadSample",
    "Source",
    "SourceIndex",
    "crop_to_mask",
]

OnBadSample = Literal["raise", "skip"]


@dataclass(frozen=True)
class ImageRef:
    """One image of a source.

    Attributes:
        key: a stable id, the file path relative to the source's image folder (the held-out
            split hashes it, so it must not depend on the order of a listing).
        path: the file.
        image_id: the dataset's id of the image (a str for every source).
        size: ``(H, W)`` when the annotations state it, else ``None``.
    """

    key: str
    path: str
    image_id: str
    size: tuple[int, int] | None = None


@dataclass(frozen=True)
class ObjectRef:
    """One object that may be cut out of an image of Z_c'.

    Attributes:
        image: the image it lies in.
        object_id: the dataset's id of the object (annotation id, mask file, cut-out file).
        class_name: its class.
        area: its mask area in pixels of the source image, when known.
    """

    image: ImageRef
    object_id: str
    class_name: str
    area: float | None = None


@dataclass
class SourceIndex:
    """What a scan found: Z_c, Z_c' and the cut-out candidates.

    Attributes:
        backgrounds: images without any instance of the class set (Z_c).
        naturals: images with at least one (Z_c'); each has a class mask.
        objects: the objects of Z_c' that pass the source's filters.
        classes: the dataset's class names that the class set resolved to.
        categories: every class name the source knows (for error messages).
    """

    backgrounds: list[ImageRef] = field(default_factory=list)
    naturals: list[ImageRef] = field(default_factory=list)
    objects: list[ObjectRef] = field(default_factory=list)
    classes: list[str] = field(default_factory=list)
    categories: list[str] = field(default_factory=list)


class BadSampleLog:
    """Apply the ``on_bad_sample`` policy: raise at once, or skip and count.

    Args:
        policy: ``"raise"`` raises the error; ``"skip"`` records it for one warning.
    """

    def __init__(self, policy: OnBadSample = "raise") -> None:
        if policy not in ("raise", "skip"):
            raise ValueError(f"on_bad_sample must be 'raise' or 'skip', got {policy!r}")
        self.policy = policy
        self.skipped: list[str] = []

    def report(self, error: DataError) -> None:
        """Raise ``error`` (policy ``raise``) or record it (policy ``skip``)."""
        if self.policy == "raise":
            raise error
        self.skipped.append(str(error))

    def warn(self, context: str, limit: int = 5) -> None:
        """Emit one warning that counts the skipped samples (nothing when none were)."""
        if not self.skipped:
            return
        shown = "\n".join(f"  {m}" for m in self.skipped[:limit])
        more = f"\n  ... and {len(self.skipped) - limit} more" if len(self.skipped) > limit else ""
        warnings.warn(
            f"{context}: skipped {len(self.skipped)} bad sample(s) (on_bad_sample='skip'):\n"
            f"{shown}{more}",
            stacklevel=2,
        )


class HeldOutSplit:
    """A deterministic held-out split of images, by hash of their keys.

    An image is held out when ``sha1(f"{seed}:{key}")`` falls in the first ``fraction`` of the
    hash range, so the split does not depend on file order and every command (training,
    ``blindkit data overlay-set``) agrees on it. ``keys_file`` (one key per line) replaces the
    hash rule by an explicit list.

    Args:
        fraction: share of images held out, in ``[0, 1]``.
        seed: salt of the hash.
        keys_file: optional file listing the held-out keys.
    """

    def __init__(self, fraction: float = 0.1, seed: int = 0, keys_file: str | None = None) -> None:
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"held-out fraction must be in [0, 1], got {fraction}")
        self.fraction, self.seed, self.keys_file = fraction, seed, keys_file
        self._keys: frozenset[str] | None = None
        if keys_file is not None:
            p = Path(keys_file)
            if not p.is_file():
                raise DataError(f"{p}: held-out keys file not found")
            try:
                text = p.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as exc:
                raise DataError(
                    f"{p}: cannot read the held-out keys file as UTF-8 text ({exc})"
                ) from None
            self._keys = frozenset(ln.strip() for ln in text.splitlines() if ln.strip())

    def __repr__(self) -> str:
        return f"HeldOutSplit(fraction={self.fraction}, seed={self.seed}, keys_file={self.keys_file!r})"

    def __call__(self, key: str) -> bool:
        """Whether the image with this key is held out."""
        if self._keys is not None:
            return key in self._keys
        digest = hashlib.sha1(key_bytes(f"{self.seed}:{key}")).digest()
        return int.from_bytes(digest[:8], "big") < self.fraction * 2**64


def crop_to_mask(rgb: Tensor, mask: Tensor, where: str) -> tuple[Tensor, Tensor]:
    """Crop ``(3, H, W)`` colours and ``(1, H, W)`` mask to the mask's bounding box.

    Raises:
        DataError: the mask is empty (naming ``where``).
    """
    on = mask[0].numpy() > 0  # NumPy: small ops, no thread-pool round trips
    rows, cols = np.flatnonzero(on.any(1)), np.flatnonzero(on.any(0))
    if rows.size == 0:
        raise DataError(f"{where}: empty mask, nothing to cut out")
    y0, y1, x0, x1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    return rgb[:, y0:y1, x0:x1], mask[:, y0:y1, x0:x1]


class Source(ABC):
    """Base of every overlay source and mask provider.

    Args:
        name: a label for messages and records.
    """

    def __init__(self, name: str) -> None:
        self.name = name

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"

    @abstractmethod
    def scan(self, class_set: ClassSet | None, bad: BadSampleLog) -> SourceIndex:
        """Split the source into Z_c / Z_c' and list its cut-out candidates.

        Sources resolve the class set leniently (a class may live in another source of the
        same datamodule), but raise :class:`~blindkit.data.errors.ClassSetError` when it
        matches none of their classes; :class:`~blindkit.data.BlindDataModule` then checks that
        every named class was found somewhere.

        Args:
            class_set: the target classes; ``None`` only for sources without classes
                (plain image folders).
            bad: where to report bad samples (raise or skip-and-count).
        """

    def list_categories(self) -> list[str] | None:
        """Every class name the source knows, read cheaply (no image decoded), or ``None``.

        ``blindkit recipe validate`` checks a recipe's class set against it, so a source that
        can list its classes (an annotation file, mask file names) should: a misspelt class is
        then an error before training. ``None`` (the default) means "only known at setup".
        """
        return None

    def check(self, class_set: ClassSet | None, sample: int = 16) -> list[str]:
        """Open a sample of the source's files and return one line per problem found.

        ``blindkit recipe validate`` calls it; the default checks nothing. Sources whose
        files can be wrong in ways a scan would only meet mid-training (mask encodings, sizes,
        names) override it.

        Args:
            class_set: the recipe's class set.
            sample: how many files to open at most.
        """
        return []

    def load_image(self, ref: ImageRef) -> Tensor:
        """``(3, H, W)`` float image; checks the size the annotations state.

        Raises:
            BadImageError: unreadable file or a size other than the annotated one.
        """
        x = read_image(ref.path)
        if ref.size is not None and tuple(x.shape[1:]) != ref.size:
            raise BadImageError(
                f"{ref.path}: image is {x.shape[1]}x{x.shape[2]} but {self.name} says "
                f"{ref.size[0]}x{ref.size[1]} (image id {ref.image_id})"
            )
        return x

    def load_class_mask(self, ref: ImageRef, size: tuple[int, int]) -> Tensor:
        """``(1, H, W)`` binary mask of every class-set pixel of a natural image (Z_c').

        Args:
            ref: the image.
            size: ``(H, W)`` of the image as loaded.
        """
        raise DataError(f"{self.name}: {type(self).__name__} has no natural images with masks")

    def load_natural(self, ref: ImageRef) -> tuple[Tensor, Tensor]:
        """A natural image of Z_c' and its class mask.

        Raises:
            BadImageError: the image cannot be read.
            MaskError: the mask cannot be made or does not match the image's size.
        """
        image = self.load_image(ref)
        size = (int(image.shape[1]), int(image.shape[2]))
        mask = self.load_class_mask(ref, size)
        if tuple(mask.shape) != (1, *size):
            raise MaskError(
                f"{self.name}: mask of image {ref.image_id} ({ref.path}) is "
                f"{tuple(mask.shape[1:])} but the image is {size}"
            )
        return image, mask

    def load_objects(
        self, ref: ImageRef, objects: Sequence[ObjectRef]
    ) -> list[tuple[Tensor, Tensor]]:
        """Cut ``objects`` out of image ``ref``.

        Returns:
            Per object, ``(3, h, w)`` colours and a ``(1, h, w)`` mask cropped to its box.
        """
        raise DataError(f"{self.name}: {type(self).__name__} has no objects to cut out")


def relative_key(path: str | os.PathLike[str], root: str | os.PathLike[str]) -> str:
    """``path`` relative to ``root`` in POSIX form (the key of :class:`ImageRef`)."""
    return Path(os.path.relpath(path, root)).as_posix()


# Every overlay source and mask provider is a Source (checked when it is registered).
REGISTRY.declare_base("overlay_source", Source)
REGISTRY.declare_base("mask_provider", Source)
