"""``SegmenterMasks``: class masks from your own segmentation callable, for unannotated images.

Every image of a folder is segmented once, when the datamodule scans its sources: images
where the segmenter finds nothing are backgrounds (Z_c); the others are natural images
(Z_c') with that mask, and each connected region of at least ``min_area`` pixels is one
object to cut out. Masks are kept bit-packed in memory, or as PNGs under ``cache_dir``,
which later runs read instead of segmenting again.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import Tensor

from blindkit.data import ClassSet
from blindkit.data.cutouts import progress_bar
from blindkit.data.errors import DataError, EmptySplitError, MaskError
from blindkit.data.folders import list_images
from blindkit.data.io import write_png
from blindkit.data.masks import read_mask
from blindkit.data.source import (
    BadSampleLog,
    ImageRef,
    ObjectRef,
    Source,
    SourceIndex,
    crop_to_mask,
    relative_key,
)
from blindkit.registry import register
from blindkit_segmasks.segmenters import Segmenter

__all__ = ["SegmenterMasks"]

Packed = tuple[np.ndarray, tuple[int, int]]


@register("mask_provider", "segmenter-masks")
class SegmenterMasks(Source):
    """Images of a folder with masks of ``class_name`` made by ``segmenter``.

    Args:
        image_dir: the images.
        segmenter: ``(3, H, W)`` float image -> ``(H, W)`` or ``(1, H, W)`` mask (bool, or a
            probability thresholded at ``threshold``): a :class:`Segmenter` (``class_path``)
            or any function (its import path).
        class_name: the class the segmenter finds; the class set must name it.
        threshold: probability above which a pixel is of the class.
        min_area: smallest connected region (pixels) to cut out as an object.
        recursive: also read sub-folders.
        cache_dir: write each mask there as a PNG and reuse it on later scans.
        progress: show a progress bar while segmenting.
        name: label for messages; defaults to the folder name.
    """

    def __init__(
        self,
        image_dir: str,
        segmenter: Segmenter | Callable[[Tensor], Tensor],
        class_name: str,
        threshold: float = 0.5,
        min_area: float = 64.0,
        recursive: bool = True,
        cache_dir: str | None = None,
        progress: bool = False,
        name: str | None = None,
    ) -> None:
        super().__init__(name or Path(image_dir).name)
        if not callable(segmenter):
            raise TypeError(f"segmenter must be callable, got {type(segmenter).__name__}")
        self.image_dir, self.segmenter, self.class_name = str(image_dir), segmenter, class_name
        self.threshold, self.min_area, self.recursive = threshold, float(min_area), recursive
        self.cache_dir, self.progress = cache_dir, progress
        self._masks: dict[str, Packed | str] = {}

    # ------------------------------------------------------------------ segmenting
    def segment(self, image: Tensor, where: str) -> Tensor:
        """The segmenter's binary ``(H, W)`` bool mask of ``image``.

        Raises:
            MaskError: the segmenter failed, or returned another shape or non-finite values.
        """
        try:
            with torch.no_grad():
                out = torch.as_tensor(self.segmenter(image))
        except Exception as exc:
            raise MaskError(
                f"{where}: segmenter {self.segmenter!r} failed: {type(exc).__name__}: {exc}"
            ) from None
        h, w = int(image.shape[1]), int(image.shape[2])
        if out.ndim == 3 and out.shape[0] == 1:
            out = out[0]
        if tuple(out.shape) != (h, w):
            raise MaskError(
                f"{where}: segmenter {self.segmenter!r} returned shape {tuple(out.shape)}; "
                f"expected (H, W) = ({h}, {w}) or (1, H, W)"
            )
        if out.dtype == torch.bool:
            return out.cpu()
        out = out.float().cpu()
        if not bool(torch.isfinite(out).all()):
            raise MaskError(f"{where}: segmenter {self.segmenter!r} returned non-finite values")
        return out > self.threshold

    def _cache_file(self, key: str) -> Path | None:
        return None if self.cache_dir is None else Path(self.cache_dir) / f"{key}.mask.png"

    def _mask_of(self, ref: ImageRef) -> np.ndarray:
        stored = self._masks.get(ref.key)
        if stored is None:
            raise MaskError(f"{self.name}: image {ref.path} has no {self.class_name!r} mask")
        if isinstance(stored, str):
            return read_mask(stored)[0].numpy() > 0
        bits, (h, w) = stored
        return np.unpackbits(bits, count=h * w).reshape(h, w).astype(bool)

    # ------------------------------------------------------------------ Source
    def list_categories(self) -> list[str]:
        """The one class this source makes (``class_name``), for ``blindkit recipe validate``."""
        return [self.class_name]

    def scan(self, class_set: ClassSet | None, bad: BadSampleLog) -> SourceIndex:
        if class_set is None:
            raise DataError(f"{self.name}: SegmenterMasks needs a class set")
        class_set.resolve({0: self.class_name}, source=self.name, strict=False)
        files = list_images(self.image_dir, self.recursive)
        if not files:
            raise EmptySplitError(f"{self.image_dir}: no images")
        index = SourceIndex(classes=[self.class_name], categories=[self.class_name])
        self._masks = {}
        bar = progress_bar(len(files), f"segment {self.name}", self.progress)
        for f in files:
            key = relative_key(f, self.image_dir)
            ref = ImageRef(key, str(f), key)
            try:
                mask = self._scan_one(ref)
            except DataError as exc:
                bad.report(exc)
                mask = None
            if bar is not None:
                bar.update(1)
            if mask is None:
                continue
            if not mask.any():
                index.backgrounds.append(ref)
                continue
            index.naturals.append(ref)
            n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
            for k in range(1, n):
                area = float(stats[k, cv2.CC_STAT_AREA])
                if area >= self.min_area:
                    index.objects.append(ObjectRef(ref, f"{key}#{k}", self.class_name, area))
        if bar is not None:
            bar.close()
        return index

    def _scan_one(self, ref: ImageRef) -> np.ndarray:
        cache = self._cache_file(ref.key)
        if cache is not None and cache.is_file():
            mask = read_mask(cache)[0].numpy() > 0
        else:
            image = self.load_image(ref)
            mask = self.segment(image, ref.path).numpy()
            if cache is not None:
                write_png(cache, torch.from_numpy(mask.astype(np.float32))[None])
        if cache is not None:
            self._masks[ref.key] = str(cache)
        else:
            self._masks[ref.key] = (np.packbits(mask), (int(mask.shape[0]), int(mask.shape[1])))
        return mask

    def load_class_mask(self, ref: ImageRef, size: tuple[int, int]) -> Tensor:
        mask = self._mask_of(ref)
        if mask.shape != size:
            raise MaskError(
                f"{self.name}: mask of {ref.path} is {mask.shape} but the image is {size}"
            )
        return torch.from_numpy(mask.astype(np.float32))[None]

    def load_objects(
        self, ref: ImageRef, objects: Sequence[ObjectRef]
    ) -> list[tuple[Tensor, Tensor]]:
        image = self.load_image(ref)
        mask = self._mask_of(ref)
        _, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
        out = []
        for obj in objects:
            k = int(obj.object_id.rsplit("#", 1)[1])
            region = torch.from_numpy((labels == k).astype(np.float32))[None]
            out.append(crop_to_mask(image, region, f"{ref.path} region {k}"))
        return out
