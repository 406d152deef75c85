"""Folder sources: plain background images, RGBA cut-outs, and images with mask files.

* :class:`ImageFolder` - backgrounds only: every image is taken to lack the classes (Z_c).
* :class:`CutoutFolder` - RGBA PNG cut-outs (alpha = mask), ``root/<class>/*.png`` or a flat
  folder of one class; for users who have cut-outs but no annotations.
* :class:`MaskFolder` - images with per-class mask PNGs in the CelebAMask-HQ layout
  (``<id>_<class>.png``, e.g. ``00012_eye_g.png``), for face-attribute blindness (glasses,
  hats). Registered as a ``mask_provider``.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor

from blindkit.data.class_sets import ClassSet
from blindkit.data.errors import BadImageError, DataError, EmptySplitError, MaskError
from blindkit.data.io import IMAGE_SUFFIXES, read_mask, read_rgba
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

__all__ = ["CutoutFolder", "ImageFolder", "MaskFolder", "list_images"]


def list_images(
    root: str | Path, recursive: bool = True, suffixes: Sequence[str] = IMAGE_SUFFIXES
) -> list[Path]:
    """Image files under ``root``, sorted; hidden files are ignored.

    Raises:
        DataError: ``root`` is not a folder.
    """
    r = Path(root)
    if not r.is_dir():
        raise DataError(f"{r}: folder not found")
    it = r.rglob("*") if recursive else r.glob("*")
    return sorted(
        p for p in it if p.is_file() and p.suffix.lower() in suffixes and not p.name.startswith(".")
    )


@register("overlay_source", "image-folder")
class ImageFolder(Source):
    """Plain images used as backgrounds (Z_c); the class set is not consulted.

    Args:
        root: the folder.
        recursive: also read sub-folders.
        name: label for messages; defaults to the folder name.
    """

    def __init__(self, root: str, recursive: bool = True, name: str | None = None) -> None:
        super().__init__(name or Path(root).name)
        self.root, self.recursive = str(root), recursive

    def scan(self, class_set: ClassSet | None, bad: BadSampleLog) -> SourceIndex:
        files = list_images(self.root, self.recursive)
        if not files:
            raise EmptySplitError(f"{self.root}: no images ({', '.join(IMAGE_SUFFIXES)})")
        refs = [
            ImageRef(relative_key(f, self.root), str(f), relative_key(f, self.root)) for f in files
        ]
        return SourceIndex(backgrounds=refs)


@register("overlay_source", "cutout-folder")
class CutoutFolder(Source):
    """RGBA PNG cut-outs: ``root/<class>/*.png``, or a flat ``root/*.png`` of one class.

    Args:
        root: the folder.
        class_name: the class of a flat folder; ``None`` takes the class set's name.
        min_area: smallest alpha area (pixels with alpha > 0.5) of a usable cut-out.
        name: label for messages; defaults to the folder name.
    """

    def __init__(
        self,
        root: str,
        class_name: str | None = None,
        min_area: float = 16.0,
        name: str | None = None,
    ) -> None:
        super().__init__(name or Path(root).name)
        self.root, self.class_name, self.min_area = str(root), class_name, float(min_area)

    def scan(self, class_set: ClassSet | None, bad: BadSampleLog) -> SourceIndex:
        root = Path(self.root)
        files = list_images(root, recursive=True, suffixes=(".png",))
        by_class: dict[str, list[Path]] = {}
        for f in files:
            rel = f.relative_to(root)
            if len(rel.parts) == 1:
                cname = self.class_name or (class_set.name if class_set else root.name)
            else:
                cname = rel.parts[0]
            by_class.setdefault(cname, []).append(f)
        if not by_class:
            raise EmptySplitError(f"{root}: no PNG cut-outs")
        cats = dict(enumerate(sorted(by_class)))
        wanted = set(cats.values())
        if class_set is not None:
            wanted = set(class_set.resolve(cats, source=str(root), strict=False).values())
        index = SourceIndex(classes=sorted(wanted), categories=sorted(by_class))
        for cname in sorted(wanted):
            for f in by_class[cname]:
                key = relative_key(f, root)
                index.objects.append(ObjectRef(ImageRef(key, str(f), key), key, cname))
        return index

    def load_objects(
        self, ref: ImageRef, objects: Sequence[ObjectRef]
    ) -> list[tuple[Tensor, Tensor]]:
        rgb, alpha = read_rgba(ref.path)
        if alpha is None:
            raise BadImageError(f"{ref.path}: cut-out has no alpha channel (need RGBA PNG)")
        if float((alpha > 0.5).sum()) < max(self.min_area, 1.0):
            raise BadImageError(
                f"{ref.path}: cut-out alpha covers {int((alpha > 0.5).sum())} pixels, fewer than "
                f"min_area={self.min_area:g}"
            )
        return [crop_to_mask(rgb, alpha, ref.path)] * len(objects)


_MASK_NAME = re.compile(r"^(?P<id>[^_]+)_(?P<cls>.+)$")


def _norm_id(s: str) -> str:
    return str(int(s)) if s.isdigit() else s


@register("mask_provider", "mask-folder")
class MaskFolder(Source):
    """Images with per-class mask PNGs named ``<id>_<class>.png`` (CelebAMask-HQ layout).

    Masks are searched recursively under ``mask_dir`` (CelebAMask-HQ spreads them over
    numbered sub-folders). ``<id>`` has no underscore and matches the image's file stem; all-digit
    ids compare as numbers (``00012`` = ``12``). A class is everything after the first ``_``
    (``eye_g``). Images with a non-empty mask of the class set are Z_c'; each such mask file is one
    object to cut out; all other images are Z_c.

    Args:
        image_dir: the images.
        mask_dir: the mask PNGs (may equal ``image_dir``).
        resize_masks: resize masks of another size to their image (nearest neighbour);
            CelebAMask-HQ's masks are 512 px for 1024 px images. Otherwise a size mismatch is
            a :class:`MaskError`.
        min_area: smallest mask area (pixels, at the mask's own size) of an object to cut out.
        name: label for messages; defaults to the image folder's name.
    """

    def __init__(
        self,
        image_dir: str,
        mask_dir: str,
        resize_masks: bool = False,
        min_area: float = 64.0,
        name: str | None = None,
    ) -> None:
        super().__init__(name or Path(image_dir).name)
        self.image_dir, self.mask_dir = str(image_dir), str(mask_dir)
        self.resize_masks, self.min_area = resize_masks, float(min_area)
        self._masks: dict[str, list[str]] = {}  # image key -> class mask files

    def scan(self, class_set: ClassSet | None, bad: BadSampleLog) -> SourceIndex:
        if class_set is None:
            raise DataError(f"{self.name}: MaskFolder needs a class set")
        mask_files = list_images(self.mask_dir, recursive=True, suffixes=(".png",))
        mask_set = {p.resolve() for p in mask_files}
        images: dict[str, Path] = {}
        for f in list_images(self.image_dir, recursive=False):
            if f.resolve() in mask_set:
                continue  # masks beside their images
            images.setdefault(_norm_id(f.stem), f)
        if not images:
            raise EmptySplitError(f"{self.image_dir}: no images")
        per_image: dict[str, list[tuple[str, Path]]] = {}
        classes: set[str] = set()
        for m in mask_files:
            match = _MASK_NAME.match(m.stem)
            if match is None:
                bad.report(MaskError(f"{m}: mask name is not <id>_<class>.png"))
                continue
            iid, cls = _norm_id(match["id"]), match["cls"]
            if iid not in images:
                bad.report(MaskError(f"{m}: names image id {match['id']}, not in {self.image_dir}"))
                continue
            classes.add(cls)
            per_image.setdefault(iid, []).append((cls, m))
        cats = dict(enumerate(sorted(classes)))
        targets = (
            set(class_set.resolve(cats, self.mask_dir, strict=False).values()) if cats else set()
        )
        if not targets:
            raise EmptySplitError(f"{self.mask_dir}: no <id>_<class>.png masks found")
        index = SourceIndex(classes=sorted(targets), categories=sorted(classes))
        self._masks = {}
        for iid, f in sorted(images.items()):
            ref = ImageRef(relative_key(f, self.image_dir), str(f), iid)
            objs = []
            for cls, m in per_image.get(iid, []):
                if cls not in targets:
                    continue
                try:
                    area = float(read_mask(m).sum())
                except DataError as exc:
                    bad.report(exc)
                    continue
                if area > 0:
                    objs.append((cls, m, area))
            if not objs:
                index.backgrounds.append(ref)
                continue
            index.naturals.append(ref)
            self._masks[ref.key] = [str(m) for _, m, _ in objs]
            index.objects += [
                ObjectRef(ref, relative_key(m, self.mask_dir), cls, a)
                for cls, m, a in objs
                if a >= self.min_area
            ]
        return index

    def _fit(self, mask: Tensor, size: tuple[int, int], file: str) -> Tensor:
        if tuple(mask.shape[1:]) == size:
            return mask
        if not self.resize_masks:
            raise MaskError(
                f"{file}: mask is {mask.shape[1]}x{mask.shape[2]} but its image is "
                f"{size[0]}x{size[1]} (set resize_masks=True to resize)"
            )
        return F.interpolate(mask[None], size=size, mode="nearest-exact")[0]

    def load_class_mask(self, ref: ImageRef, size: tuple[int, int]) -> Tensor:
        files = self._masks.get(ref.key)
        if not files:
            raise MaskError(f"{self.name}: image {ref.path} has no class mask")
        out = torch.zeros(1, *size)
        for f in files:
            out = torch.maximum(out, self._fit(read_mask(f), size, f))
        return out

    def load_objects(
        self, ref: ImageRef, objects: Sequence[ObjectRef]
    ) -> list[tuple[Tensor, Tensor]]:
        image = self.load_image(ref)
        size = (int(image.shape[1]), int(image.shape[2]))
        out = []
        for obj in objects:
            f = str(Path(self.mask_dir) / obj.object_id)
            out.append(crop_to_mask(image, self._fit(read_mask(f), size, f), f))
        return out
