"""Folder sources: plain background images, RGBA cut-outs, and images with mask files.

* :class:`ImageFolder` - backgrounds only: every image is taken to lack the classes (Z_c).
* :class:`CutoutFolder` - RGBA PNG cut-outs (alpha = mask), ``root/<class>/*.png`` or a flat
  folder of one class; for users who have cut-outs but no annotations.
* :class:`MaskFolder` - images with per-class mask PNGs in the CelebAMask-HQ layout
  (``<id>_<class>.png``, e.g. ``00012_eye_g.png``), for face-attribute blindness (glasses,
  hats). Registered as a ``mask_provider``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Collection, Sequence
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor

from blindkit.data.class_sets import ClassSet
from blindkit.data.errors import BadImageError, DataError, EmptySplitError, MaskError
from blindkit.data.io import IMAGE_SUFFIXES, max_image_pixels, read_rgba
from blindkit.data.masks import MaskEncoding, read_mask, read_mask_labels
from blindkit.data.source import (
    BadSampleLog,
    ImageRef,
    ObjectRef,
    Source,
    SourceIndex,
    crop_to_mask,
    relative_key,
)
from blindkit.files import os_reason, shown
from blindkit.registry import register

__all__ = ["CutoutFolder", "ImageFolder", "MaskFolder", "list_images"]


def list_images(
    root: str | bytes | os.PathLike[str],
    recursive: bool = True,
    suffixes: Sequence[str] = IMAGE_SUFFIXES,
) -> list[Path]:
    """Image files under ``root``, sorted; hidden files are ignored.

    Any name the OS takes is listed (a name that is not UTF-8 comes back surrogate-escaped).

    Raises:
        DataError: ``root`` is not a folder, or cannot be listed (naming it and the reason).
    """
    r = Path(os.fsdecode(root))
    if not r.is_dir():
        raise DataError(f"{shown(r)}: folder not found")
    try:
        found = list(r.rglob("*") if recursive else r.glob("*"))
        return sorted(
            p
            for p in found
            if p.suffix.lower() in suffixes and not p.name.startswith(".") and p.is_file()
        )
    except OSError as exc:
        raise DataError(f"{shown(r)}: cannot list: {os_reason(exc)}") from exc


@register("overlay_source", "image-folder")
class ImageFolder(Source):
    """Plain images used as backgrounds (Z_c); the class set is not consulted.

    Args:
        root: the folder.
        recursive: also read sub-folders.
        name: label for messages; defaults to the folder name.
    """

    def __init__(self, root: str, recursive: bool = True, name: str | None = None) -> None:
        super().__init__(name or shown(Path(root).name))
        self.root, self.recursive = os.fsdecode(root), recursive

    def scan(self, class_set: ClassSet | None, bad: BadSampleLog) -> SourceIndex:
        max_image_pixels()  # a bad BLINDKIT_MAX_IMAGE_PIXELS stops here, never skipped per image
        files = list_images(self.root, self.recursive)
        if not files:
            raise EmptySplitError(f"{shown(self.root)}: no images ({', '.join(IMAGE_SUFFIXES)})")
        refs = [ImageRef(_key(f, self.root), str(f), _key(f, self.root)) for f in files]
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
        super().__init__(name or shown(Path(root).name))
        self.root, self.class_name = os.fsdecode(root), class_name
        self.min_area = float(min_area)

    def scan(self, class_set: ClassSet | None, bad: BadSampleLog) -> SourceIndex:
        max_image_pixels()  # a bad BLINDKIT_MAX_IMAGE_PIXELS stops here, never skipped per image
        root = Path(self.root)
        files = list_images(root, recursive=True, suffixes=(".png",))
        by_class: dict[str, list[Path]] = {}
        for f in files:
            rel = f.relative_to(root)
            if len(rel.parts) == 1:
                cname = self.class_name or (class_set.name if class_set else shown(root.name))
            else:
                cname = shown(rel.parts[0])  # a class name is text: printable
            by_class.setdefault(cname, []).append(f)
        if not by_class:
            raise EmptySplitError(f"{shown(root)}: no PNG cut-outs")
        cats = dict(enumerate(sorted(by_class)))
        wanted = set(cats.values())
        if class_set is not None:
            wanted = set(class_set.resolve(cats, source=str(root), strict=False).values())
        index = SourceIndex(classes=sorted(wanted), categories=sorted(by_class))
        for cname in sorted(wanted):
            for f in by_class[cname]:
                key = _key(f, root)
                index.objects.append(ObjectRef(ImageRef(key, str(f), key), key, cname))
        return index

    def list_categories(self) -> list[str] | None:
        """Sub-folder names, plus ``class_name`` for flat files (``None`` if it is unset)."""
        root = Path(self.root)
        names: set[str] = set()
        for f in list_images(root, recursive=True, suffixes=(".png",)):
            parts = f.relative_to(root).parts
            if len(parts) > 1:
                names.add(shown(parts[0]))
            elif self.class_name is None:
                return None  # a flat file takes the class set's name
            else:
                names.add(self.class_name)
        return sorted(names)

    def check(self, class_set: ClassSet | None, sample: int = 16) -> list[str]:
        """Open the first ``sample`` cut-outs: readable, with an alpha channel."""
        try:
            files = list_images(self.root, recursive=True, suffixes=(".png",))
        except DataError as exc:
            return [str(exc)]
        if not files:
            return [f"{shown(self.root)}: no PNG cut-outs"]
        problems = []
        for f in files[:sample]:
            try:
                _, alpha = read_rgba(f)
            except DataError as exc:
                problems.append(str(exc))
                continue
            if alpha is None:
                problems.append(f"{shown(f)}: cut-out has no alpha channel (need RGBA PNG)")
        return problems

    def load_objects(
        self, ref: ImageRef, objects: Sequence[ObjectRef]
    ) -> list[tuple[Tensor, Tensor]]:
        rgb, alpha = read_rgba(ref.path)
        if alpha is None:
            raise BadImageError(f"{shown(ref.path)}: cut-out has no alpha channel (need RGBA PNG)")
        if float((alpha > 0.5).sum()) < max(self.min_area, 1.0):
            raise BadImageError(
                f"{shown(ref.path)}: cut-out alpha covers {int((alpha > 0.5).sum())} pixels, "
                f"fewer than min_area={self.min_area:g}"
            )
        return [crop_to_mask(rgb, alpha, ref.path)] * len(objects)


def _key(path: Path, root: str | Path) -> str:
    r"""The :class:`ImageRef` key of ``path``: relative to ``root``, printable.

    A name that is not UTF-8 is shown escaped (``caf\xe9``), so keys hash, print and go into
    manifests like any text; a valid UTF-8 name is its own key, as before.
    """
    return shown(relative_key(path, root))


def _norm_id(s: str) -> str:
    return str(int(s)) if s.isdigit() else s


_INSTANCE_SUFFIX = re.compile(r"^(?P<cls>.+?)_(?P<k>\d+)$")


def split_mask_name(stem: str, image_ids: Collection[str]) -> tuple[str, str] | None:
    r"""Split a mask file stem ``<id>_<class>`` or ``<id>_<class>_<k>`` into ``(id, class)``.

    ``<id>`` is the longest prefix (ending before an ``_``) that is the id of an image in
    ``image_ids`` (normalised: ``00012`` = ``12``), so ids may hold underscores; a trailing
    ``_<digits>`` after the class is an instance number and is not part of the class.

    Returns:
        ``(normalised id, class)``, or ``None`` when no prefix names an image. A class that
        is not UTF-8 is returned in its printable form (``caf\xe9``), as a recipe names it.
    """
    cuts = [i for i, ch in enumerate(stem) if ch == "_"]
    for i in reversed(cuts):
        iid, rest = _norm_id(stem[:i]), stem[i + 1 :]
        if iid in image_ids and rest:
            m = _INSTANCE_SUFFIX.match(rest)
            return iid, shown(m["cls"] if m else rest)  # a class name is text: printable
    return None


@register("mask_provider", "mask-folder")
class MaskFolder(Source):
    """Images with per-class or per-instance mask PNGs (CelebAMask-HQ layout and its extensions).

    Masks are searched recursively under ``mask_dir`` (CelebAMask-HQ spreads them over
    numbered sub-folders) and named ``<id>_<class>.png`` (one class mask per image, e.g.
    ``00012_eye_g.png``) or ``<id>_<class>_<k>.png`` (one file per instance). ``<id>`` is an
    image's file stem (it may hold underscores; all-digit ids compare as numbers, ``00012`` =
    ``12``). Each file is decoded by :func:`blindkit.data.masks.read_mask_labels`: a file may
    hold several instances (an instance-id or palette image), and each instance is one object to
    cut out. Images with a non-empty mask of the class set are Z_c'; all other images are Z_c.

    Args:
        image_dir: the images.
        mask_dir: the mask PNGs (may equal ``image_dir``).
        resize_masks: resize masks of another size to their image (nearest neighbour);
            CelebAMask-HQ's masks are 512 px for 1024 px images. Otherwise a size mismatch is
            a :class:`MaskError`.
        min_area: smallest mask area (pixels, at the mask's own size) of an object to cut out.
        encoding: how mask values are read: ``"auto"`` (the rules of
            :mod:`blindkit.data.masks`), ``"binary"``, ``"soft"`` or ``"labels"``.
        name: label for messages; defaults to the image folder's name.
    """

    def __init__(
        self,
        image_dir: str,
        mask_dir: str,
        resize_masks: bool = False,
        min_area: float = 64.0,
        encoding: MaskEncoding = "auto",
        name: str | None = None,
    ) -> None:
        super().__init__(name or shown(Path(image_dir).name))
        if encoding not in ("auto", "binary", "soft", "labels"):
            raise MaskError(
                f"{self.name}: encoding must be 'auto', 'binary', 'soft' or 'labels', "
                f"got {encoding!r}"
            )
        self.image_dir, self.mask_dir = os.fsdecode(image_dir), os.fsdecode(mask_dir)
        self.resize_masks, self.min_area = resize_masks, float(min_area)
        self.encoding: MaskEncoding = encoding
        self._masks: dict[str, list[str]] = {}  # image key -> class mask files
        self._files: dict[str, str] = {}  # object id (without #k) -> its mask file

    def _images(self) -> tuple[dict[str, Path], list[Path]]:
        """Images by normalised id, and the mask files."""
        mask_files = list_images(self.mask_dir, recursive=True, suffixes=(".png",))
        mask_set = {p.resolve() for p in mask_files}
        images: dict[str, Path] = {}
        for f in list_images(self.image_dir, recursive=False):
            if f.resolve() in mask_set:
                continue  # masks beside their images
            images.setdefault(_norm_id(f.stem), f)
        if not images:
            raise EmptySplitError(f"{shown(self.image_dir)}: no images")
        return images, mask_files

    def _named(
        self, mask_files: list[Path], images: dict[str, Path], bad: BadSampleLog
    ) -> dict[str, list[tuple[str, Path]]]:
        per_image: dict[str, list[tuple[str, Path]]] = {}
        for m in mask_files:
            named = split_mask_name(m.stem, images)
            if named is None:
                bad.report(MaskError(self._unnamed(m)))
                continue
            per_image.setdefault(named[0], []).append((named[1], m))
        return per_image

    def _unnamed(self, m: Path) -> str:
        if "_" not in m.stem:
            return f"{shown(m)}: mask name is not <id>_<class>.png or <id>_<class>_<k>.png"
        return (
            f"{shown(m)}: names image id {shown(m.stem.split('_')[0])} (or a longer prefix), "
            f"which is not the stem of an image in {shown(self.image_dir)}"
        )

    def list_categories(self) -> list[str]:
        """The classes named by the mask files (no mask is decoded)."""
        images, mask_files = self._images()
        named = (split_mask_name(m.stem, images) for m in mask_files)
        return sorted({n[1] for n in named if n is not None})

    def scan(self, class_set: ClassSet | None, bad: BadSampleLog) -> SourceIndex:
        max_image_pixels()  # a bad BLINDKIT_MAX_IMAGE_PIXELS stops here, never skipped per image
        if class_set is None:
            raise DataError(f"{self.name}: MaskFolder needs a class set")
        images, mask_files = self._images()
        per_image = self._named(mask_files, images, bad)
        classes = {cls for files in per_image.values() for cls, _ in files}
        cats = dict(enumerate(sorted(classes)))
        targets = (
            set(class_set.resolve(cats, self.mask_dir, strict=False).values()) if cats else set()
        )
        if not targets:
            raise EmptySplitError(f"{shown(self.mask_dir)}: no <id>_<class>.png masks found")
        index = SourceIndex(classes=sorted(targets), categories=sorted(classes))
        self._masks, self._files = {}, {}
        for iid, f in sorted(images.items()):
            ref = ImageRef(_key(f, self.image_dir), str(f), shown(iid))
            files: list[str] = []
            objs: list[ObjectRef] = []
            for cls, m in per_image.get(iid, []):
                if cls not in targets:
                    continue
                try:
                    labels = read_mask_labels(m, self.encoding)
                except DataError as exc:
                    bad.report(exc)
                    continue
                areas = torch.bincount(labels.flatten())[1:]
                if not bool((areas > 0).any()):
                    continue
                files.append(str(m))
                key = _key(m, self.mask_dir)
                self._files[key] = str(m)
                several = int((areas > 0).sum()) > 1
                objs += [
                    ObjectRef(ref, f"{key}#{k + 1}" if several else key, cls, float(a))
                    for k, a in enumerate(areas.tolist())
                    if a > 0 and a >= self.min_area
                ]
            if not files:
                index.backgrounds.append(ref)
                continue
            index.naturals.append(ref)
            self._masks[ref.key] = files
            index.objects += objs
        return index

    def check(self, class_set: ClassSet | None, sample: int = 16) -> list[str]:
        """Open the first ``sample`` mask files: names, values and sizes against their images.

        Returns:
            one line per problem found (empty when none).
        """
        from blindkit.data.io import read_image

        problems: list[str] = []
        try:
            images, mask_files = self._images()
        except DataError as exc:
            return [str(exc)]
        if not mask_files:
            return [f"{shown(self.mask_dir)}: no mask PNGs"]
        unnamed = [m for m in mask_files if split_mask_name(m.stem, images) is None]
        if unnamed:
            problems.append(f"{self._unnamed(unnamed[0])} ({len(unnamed)} of {len(mask_files)})")
        for m in [m for m in mask_files if m not in unnamed][:sample]:
            named = split_mask_name(m.stem, images)
            assert named is not None
            try:
                labels = read_mask_labels(m, self.encoding)
                if self.resize_masks:
                    continue
                h, w = read_image(images[named[0]]).shape[1:]
            except DataError as exc:
                problems.append(str(exc))
                continue
            if tuple(labels.shape) != (h, w):
                problems.append(
                    f"{shown(m)}: mask is {labels.shape[0]}x{labels.shape[1]} but its image is "
                    f"{h}x{w} "
                    "(set resize_masks: true to resize)"
                )
        return problems

    def _fit(self, mask: Tensor, size: tuple[int, int], file: str) -> Tensor:
        if tuple(mask.shape[1:]) == size:
            return mask
        if not self.resize_masks:
            raise MaskError(
                f"{shown(file)}: mask is {mask.shape[1]}x{mask.shape[2]} but its image is "
                f"{size[0]}x{size[1]} (set resize_masks=True to resize)"
            )
        return F.interpolate(mask[None], size=size, mode="nearest-exact")[0]

    def load_class_mask(self, ref: ImageRef, size: tuple[int, int]) -> Tensor:
        files = self._masks.get(ref.key)
        if not files:
            raise MaskError(f"{self.name}: image {shown(ref.path)} has no class mask")
        out = torch.zeros(1, *size)
        for f in files:
            out = torch.maximum(out, self._fit(read_mask(f, encoding=self.encoding), size, f))
        return out

    def load_objects(
        self, ref: ImageRef, objects: Sequence[ObjectRef]
    ) -> list[tuple[Tensor, Tensor]]:
        image = self.load_image(ref)
        size = (int(image.shape[1]), int(image.shape[2]))
        out = []
        for obj in objects:
            rel, _, k = obj.object_id.partition("#")
            f = self._files.get(rel) or str(Path(self.mask_dir) / rel)
            labels = read_mask_labels(f, self.encoding)
            mask = (labels == int(k)) if k else (labels > 0)
            out.append(crop_to_mask(image, self._fit(mask.float()[None], size, f), f))
        return out
