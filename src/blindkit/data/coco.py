"""COCO-format instance annotations as an overlay source (§III-B).

The dataset is split into Z_c, the images without any instance of the class set, and Z_c', the
images with at least one; crowd regions count, so an image whose only car is a crowd region
is in Z_c' and never serves as a background. Cut-outs come from the non-crowd instances of
Z_c' that pass the area and visibility filters; crowd regions are never cut out. Masks are
decoded by pycocotools (polygons, uncompressed and compressed RLE).

The JSON is validated as it is read: every problem is an :class:`AnnotationError` naming the
file and the image or annotation id, or, under ``on_bad_sample="skip"``, a skipped entry.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np
import torch
from pycocotools import mask as mask_utils
from torch import Tensor

from blindkit.data.class_sets import ClassSet
from blindkit.data.errors import AnnotationError, BadImageError, DataError, MaskError
from blindkit.data.source import (
    BadSampleLog,
    ImageRef,
    ObjectRef,
    Source,
    SourceIndex,
    crop_to_mask,
)
from blindkit.registry import register

__all__ = ["CocoInstances", "load_coco_json", "segmentation_to_rle"]

Rle = dict[str, Any]


def load_coco_json(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a COCO JSON file and check its top-level layout.

    Raises:
        AnnotationError: the file is missing, not JSON, or lacks ``images``/``annotations``/
            ``categories`` lists.
    """
    p = Path(path)
    if not p.is_file():
        raise AnnotationError(f"{p}: annotation file not found")
    try:
        data = json.loads(p.read_bytes())
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise AnnotationError(f"{p}: not valid JSON ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise AnnotationError(f"{p}: a COCO file is a JSON object, got {type(data).__name__}")
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise AnnotationError(f"{p}: key {key!r} must be a list")
    return data


def _is_int(v: Any) -> TypeGuard[int]:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def segmentation_to_rle(seg: Any, height: int, width: int, where: str) -> Rle:
    """One compressed RLE for a COCO ``segmentation`` (polygons, or uncompressed/compressed RLE).

    Raises:
        AnnotationError: malformed, of another size than the image, or empty (zero area).
    """
    if isinstance(seg, list):
        polys = []
        for i, poly in enumerate(seg):
            if not isinstance(poly, list) or not all(_is_number(v) for v in poly):
                raise AnnotationError(f"{where}: polygon {i} must be a list of finite numbers")
            if len(poly) < 6 or len(poly) % 2:
                raise AnnotationError(
                    f"{where}: polygon {i} has {len(poly)} coordinates; a polygon needs an even "
                    "number, at least 6 (three points)"
                )
            polys.append([float(v) for v in poly])
        if not polys:
            raise AnnotationError(f"{where}: empty segmentation (no polygons)")
        rle = mask_utils.merge(mask_utils.frPyObjects(polys, height, width))
    elif isinstance(seg, dict):
        size, counts = seg.get("size"), seg.get("counts")
        if not (isinstance(size, list) and len(size) == 2 and all(_is_int(v) for v in size)):
            raise AnnotationError(f"{where}: RLE 'size' must be [height, width]")
        if list(size) != [height, width]:
            raise AnnotationError(
                f"{where}: RLE size {size[0]}x{size[1]} does not match the image {height}x{width}"
            )
        if isinstance(counts, list):
            if not all(_is_int(v) and v >= 0 for v in counts) or sum(counts) != height * width:
                raise AnnotationError(
                    f"{where}: uncompressed RLE counts must be non-negative ints summing to "
                    f"{height}*{width}"
                )
            rle = mask_utils.frPyObjects({"size": size, "counts": counts}, height, width)
        elif isinstance(counts, str):
            try:
                rle = {"size": size, "counts": counts.encode("ascii")}
                area = float(mask_utils.area(rle))
            except (UnicodeEncodeError, ValueError, TypeError) as exc:
                raise AnnotationError(f"{where}: malformed compressed RLE ({exc})") from None
            if area > height * width:
                raise AnnotationError(f"{where}: malformed compressed RLE (area {area})")
        else:
            raise AnnotationError(f"{where}: RLE 'counts' must be a list or a string")
    else:
        raise AnnotationError(
            f"{where}: 'segmentation' must be polygons (a list) or RLE (an object), "
            f"got {type(seg).__name__}"
        )
    if float(mask_utils.area(rle)) <= 0:
        raise AnnotationError(f"{where}: degenerate segmentation (zero area)")
    return rle


class _MissingImage(BadImageError):
    def __init__(self, message: str, ref: ImageRef) -> None:
        super().__init__(message)
        self.ref = ref


def _decode(rle: Rle) -> Tensor:
    with warnings.catch_warnings():  # pycocotools' __array__ predates NumPy 2's copy keyword
        warnings.simplefilter("ignore", DeprecationWarning)
        arr = mask_utils.decode(rle)
    return torch.from_numpy(np.ascontiguousarray(arr, dtype=np.float32))[None]


@register("overlay_source", "coco")
class CocoInstances(Source):
    """COCO instance annotations: Z_c / Z_c' split, natural masks, and object cut-outs.

    Args:
        annotation_file: the COCO JSON (``instances_*.json``).
        image_dir: the folder the images' ``file_name`` are relative to.
        min_area: smallest mask area, in source pixels, of an object to cut out.
        min_visibility: smallest visible fraction of an object to cut out: the share of its
            mask not covered by any other annotated region of the image (any class, crowd
            included). COCO has no depth order, so overlaps count as occlusion.
        name: label for messages; defaults to the annotation file's stem.
    """

    def __init__(
        self,
        annotation_file: str,
        image_dir: str,
        min_area: float = 256.0,
        min_visibility: float = 0.5,
        name: str | None = None,
    ) -> None:
        super().__init__(name or Path(annotation_file).stem)
        if min_area < 0 or not 0.0 <= min_visibility <= 1.0:
            raise ValueError("min_area must be >= 0 and min_visibility in [0, 1]")
        self.annotation_file, self.image_dir = str(annotation_file), str(image_dir)
        self.min_area, self.min_visibility = float(min_area), float(min_visibility)
        self.categories: dict[int, str] = {}
        self._class_rles: dict[str, list[Rle]] = {}  # image id -> class regions (crowd too)
        self._object_rles: dict[str, Rle] = {}  # object id -> region

    # ------------------------------------------------------------------ parsing
    def _image(self, i: int, im: Any) -> ImageRef:
        file = self.annotation_file
        if not isinstance(im, dict):
            raise AnnotationError(f"{file}: images[{i}] must be an object")
        iid, fname = im.get("id"), im.get("file_name")
        h, w = im.get("height"), im.get("width")
        if not _is_int(iid):
            raise AnnotationError(f"{file}: images[{i}] needs an integer 'id'")
        if not isinstance(fname, str) or not fname:
            raise AnnotationError(f"{file}: image id {iid} needs a 'file_name' string")
        if not (_is_int(h) and _is_int(w) and h > 0 and w > 0):
            raise AnnotationError(f"{file}: image id {iid} needs positive int height/width")
        path = Path(self.image_dir) / fname
        ref = ImageRef(Path(fname).as_posix(), str(path), str(iid), (int(h), int(w)))
        if not path.is_file():
            raise _MissingImage(f"{path}: file not found (image id {iid} in {file})", ref)
        return ref

    def _images(
        self, data: dict[str, Any], bad: BadSampleLog
    ) -> tuple[dict[int, ImageRef], set[int]]:
        images: dict[int, ImageRef] = {}
        dropped: set[int] = set()
        for i, im in enumerate(data["images"]):
            try:
                ref = self._image(i, im)
                if int(ref.image_id) in images or int(ref.image_id) in dropped:
                    raise AnnotationError(
                        f"{self.annotation_file}: duplicate image id {ref.image_id}"
                    )
            except _MissingImage as exc:
                bad.report(exc)
                dropped.add(int(exc.ref.image_id))
                continue
            except DataError as exc:
                bad.report(exc)
                continue
            images[int(ref.image_id)] = ref
        return images, dropped

    def _categories(self, data: dict[str, Any]) -> dict[int, str]:
        cats: dict[int, str] = {}
        for i, c in enumerate(data["categories"]):
            if not (
                isinstance(c, dict) and _is_int(c.get("id")) and isinstance(c.get("name"), str)
            ):
                raise AnnotationError(
                    f"{self.annotation_file}: categories[{i}] needs an integer 'id' and a 'name'"
                )
            if c["id"] in cats:
                raise AnnotationError(f"{self.annotation_file}: duplicate category id {c['id']}")
            cats[c["id"]] = c["name"]
        return cats

    def _annotations(
        self,
        data: dict[str, Any],
        images: dict[int, ImageRef],
        dropped: set[int],
        bad: BadSampleLog,
    ) -> dict[int, list[dict[str, Any]]]:
        file = self.annotation_file
        per_image: dict[int, list[dict[str, Any]]] = {}
        seen: set[int] = set()
        for i, a in enumerate(data["annotations"]):
            try:
                if not isinstance(a, dict) or not _is_int(a.get("id")):
                    raise AnnotationError(f"{file}: annotations[{i}] needs an integer 'id'")
                aid, iid, cid = a["id"], a.get("image_id"), a.get("category_id")
                where = f"{file}: annotation {aid}"
                crowd = a.get("iscrowd", 0)
                if aid in seen:
                    raise AnnotationError(f"{file}: duplicate annotation id {aid}")
                seen.add(aid)
                if not _is_int(iid) or not _is_int(cid) or crowd not in (0, 1):
                    raise AnnotationError(
                        f"{where}: needs integer 'image_id' and 'category_id' and 'iscrowd' 0 or 1"
                    )
                if cid not in self.categories:
                    raise AnnotationError(f"{where}: unknown category id {cid}")
                if iid not in images and iid not in dropped:
                    raise AnnotationError(f"{where}: image id {iid} is not among the images")
                if "segmentation" not in a:
                    raise AnnotationError(f"{where}: no 'segmentation'")
            except DataError as exc:
                bad.report(exc)
                continue
            if iid in dropped:  # its image was already reported and skipped
                continue
            ref = images[iid]
            h, w = ref.size or (0, 0)
            try:
                rle: Rle | None = segmentation_to_rle(
                    a["segmentation"], h, w, f"{where} (image {iid})"
                )
            except DataError as exc:
                bad.report(exc)
                rle = None  # kept: its class still decides Z_c / Z_c'
            per_image.setdefault(iid, []).append(
                {"id": aid, "cat": cid, "crowd": bool(crowd), "rle": rle}
            )
        return per_image

    # ------------------------------------------------------------------ scan
    def scan(self, class_set: ClassSet | None, bad: BadSampleLog) -> SourceIndex:
        if class_set is None:
            raise DataError(f"{self.name}: CocoInstances needs a class set")
        data = load_coco_json(self.annotation_file)
        self.categories = self._categories(data)
        targets = class_set.resolve(self.categories, source=self.annotation_file, strict=False)
        images, dropped = self._images(data, bad)
        per_image = self._annotations(data, images, dropped, bad)
        index = SourceIndex(
            classes=list(dict.fromkeys(targets.values())), categories=list(self.categories.values())
        )
        self._class_rles, self._object_rles = {}, {}
        for iid, ref in images.items():
            anns = per_image.get(iid, [])
            hits = [a for a in anns if a["cat"] in targets]
            if not hits:
                index.backgrounds.append(ref)
                continue
            index.naturals.append(ref)  # Z_c' even when every hit turns out unusable
            rles = {a["id"]: a["rle"] for a in anns if a["rle"] is not None}
            self._class_rles[ref.image_id] = [a["rle"] for a in hits if a["rle"] is not None]
            for a in hits:
                if a["crowd"] or a["rle"] is None:
                    continue
                area = float(mask_utils.area(a["rle"]))
                if area < self.min_area or self._visibility(a["id"], rles) < self.min_visibility:
                    continue
                oid = str(a["id"])
                self._object_rles[oid] = a["rle"]
                index.objects.append(ObjectRef(ref, oid, self.categories[a["cat"]], area))
        return index

    @staticmethod
    def _visibility(aid: int, rles: dict[int, Rle]) -> float:
        others = [r for k, r in rles.items() if k != aid]
        if not others:
            return 1.0
        own = rles[aid]
        covered = mask_utils.merge([own, mask_utils.merge(others)], intersect=True)
        return 1.0 - float(mask_utils.area(covered)) / max(float(mask_utils.area(own)), 1.0)

    # ------------------------------------------------------------------ loading
    def load_class_mask(self, ref: ImageRef, size: tuple[int, int]) -> Tensor:
        rles = self._class_rles.get(ref.image_id)
        if rles is None:
            raise MaskError(f"{self.name}: image id {ref.image_id} is not a natural image (Z_c')")
        if not rles:  # every class region was malformed and skipped: nothing certain to mask
            raise MaskError(f"{self.name}: image id {ref.image_id} has no valid class region")
        return _decode(mask_utils.merge(rles))

    def load_objects(
        self, ref: ImageRef, objects: Sequence[ObjectRef]
    ) -> list[tuple[Tensor, Tensor]]:
        image = self.load_image(ref)
        out = []
        for obj in objects:
            where = f"{self.annotation_file}: annotation {obj.object_id} (image {ref.image_id})"
            out.append(crop_to_mask(image, _decode(self._object_rles[obj.object_id]), where))
        return out
