"""COCO-format instance annotations as an overlay source (§III-B).

The dataset is split into Z_c, the images without any instance of the class set, and Z_c', the
images with at least one; crowd regions count, so an image whose only car is a crowd region
is in Z_c' and never serves as a background. Cut-outs come from the non-crowd instances of
Z_c' that pass the area and visibility filters; crowd regions are never cut out. Masks are
decoded by pycocotools (polygons, uncompressed and compressed RLE).

The JSON is validated as it is read: every problem is an :class:`AnnotationError` naming the
file and the image or annotation id, or, under ``on_bad_sample="skip"``, a skipped entry.

The scan reads the annotations alone (no image is decoded; files are only checked to exist) and
keeps, for the loaders, just the class regions of Z_c' as compressed RLE in one buffer
(:class:`~blindkit.data.coco_index.RleStore`), so full COCO (118k images, 860k instances)
scans in well under a minute and a few hundred MB.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from pycocotools import mask as mask_utils
from torch import Tensor

from blindkit.data.class_sets import ClassSet
from blindkit.data.coco_index import PackedPolygons, RleStore, Row, parse_instances
from blindkit.data.coco_scan import (
    Annotations,
    IndexBuilder,
    Rle,
    _is_int,
    segmentation_to_rle,
)
from blindkit.data.errors import AnnotationError, BadImageError, DataError, MaskError
from blindkit.data.io import max_image_pixels
from blindkit.data.source import (
    BadSampleLog,
    ImageRef,
    ObjectRef,
    Source,
    SourceIndex,
    crop_to_mask,
)
from blindkit.files import shown
from blindkit.registry import register

__all__ = ["CocoInstances", "load_coco_json", "segmentation_to_rle"]


def load_coco_json(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a COCO JSON file and check its top-level layout.

    Raises:
        AnnotationError: the file is missing, not JSON, or lacks ``images``/``annotations``/
            ``categories`` lists.
    """
    return _load(path, pack=False)[0]


def _load(path: str | os.PathLike[str], pack: bool) -> tuple[dict[str, Any], PackedPolygons | None]:
    p = Path(os.fsdecode(path))
    name = shown(p)
    if not p.is_file():
        raise AnnotationError(f"{name}: annotation file not found")
    try:
        raw = p.read_bytes()
        text = raw.decode(json.detect_encoding(raw), "surrogatepass")  # as json.loads(bytes)
        del raw
        data, packed = parse_instances(text) if pack else (json.loads(text), None)
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise AnnotationError(f"{name}: not valid JSON ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise AnnotationError(f"{name}: a COCO file is a JSON object, got {type(data).__name__}")
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise AnnotationError(f"{name}: key {key!r} must be a list")
    return data, packed


class _MissingImage(BadImageError):
    def __init__(self, message: str, ref: ImageRef) -> None:
        super().__init__(message)
        self.ref = ref


def _decode(rle: Rle) -> Tensor:
    with warnings.catch_warnings():  # pycocotools' __array__ predates NumPy 2's copy keyword
        warnings.simplefilter("ignore", DeprecationWarning)
        arr = mask_utils.decode(rle)
    return torch.from_numpy(np.ascontiguousarray(arr, dtype=np.float32))[None]


_NO_SEGMENTATION = object()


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
        name: label for messages and for ``background_sources``; defaults to the annotation
            file's stem (so give each source a name when two files share a stem, such as
            ``instances.json``: the datamodule refuses two sources of one name).
        complete: whether every object of every category in the listed images is annotated.
            ``False`` (a set that annotates only some classes, or one object per photo, such
            as ``coco_person1k``) means an image without an annotation of the class may still
            show it, so the source yields **no background** (Z_c); its natural images and
            cut-outs are used as usual.

    Note:
        ``min_area`` is in the source's own pixels, before any resizing: mixing sets stored at
        640 px and at 320 px needs a threshold per source (a quarter for the half-size set)
        for the same objects to pass.
    """

    def __init__(
        self,
        annotation_file: str,
        image_dir: str,
        min_area: float = 256.0,
        min_visibility: float = 0.5,
        name: str | None = None,
        complete: bool = True,
    ) -> None:
        super().__init__(name or shown(Path(os.fsdecode(annotation_file)).stem))
        self.complete = bool(complete)
        if min_area < 0 or not 0.0 <= min_visibility <= 1.0:
            raise ValueError("min_area must be >= 0 and min_visibility in [0, 1]")
        self.annotation_file = os.fsdecode(annotation_file)
        self.image_dir = os.fsdecode(image_dir)
        self.min_area, self.min_visibility = float(min_area), float(min_visibility)
        self.categories: dict[int, str] = {}
        self._store = RleStore()  # class regions of Z_c' (crowd too), compressed RLE
        self._nat_ids = np.zeros(0, np.int64)  # natural image ids, sorted
        self._nat_range = np.zeros((0, 2), np.int64)  # their class regions in the store
        self._obj_ids = np.zeros(0, np.int64)  # object (annotation) ids, sorted
        self._obj_rle = np.zeros(0, np.int64)  # their region in the store

    # ------------------------------------------------------------------ parsing
    def _image(self, i: int, im: Any) -> ImageRef:
        file = shown(self.annotation_file)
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
        path = os.path.join(self.image_dir, fname)
        key = shown(Path(fname).as_posix())  # printable: it is hashed, shown and recorded
        ref = ImageRef(key, str(Path(path)), str(iid), (int(h), int(w)))
        if not os.path.isfile(path):
            raise _MissingImage(
                f"{shown(ref.path)}: file not found (image id {iid} in {file})", ref
            )
        return ref

    def _images(
        self, data: dict[str, Any], bad: BadSampleLog
    ) -> tuple[list[ImageRef], dict[int, int], set[int]]:
        refs: list[ImageRef] = []
        rows: dict[int, int] = {}  # image id -> index in refs
        dropped: set[int] = set()
        for i, im in enumerate(data["images"]):
            try:
                ref = self._image(i, im)
                if int(ref.image_id) in rows or int(ref.image_id) in dropped:
                    raise AnnotationError(
                        f"{shown(self.annotation_file)}: duplicate image id {ref.image_id}"
                    )
            except _MissingImage as exc:
                bad.report(exc)
                dropped.add(int(exc.ref.image_id))
                continue
            except DataError as exc:
                bad.report(exc)
                continue
            rows[int(ref.image_id)] = len(refs)
            refs.append(ref)
        return refs, rows, dropped

    def _categories(self, data: dict[str, Any]) -> dict[int, str]:
        cats: dict[int, str] = {}
        for i, c in enumerate(data["categories"]):
            if not (
                isinstance(c, dict) and _is_int(c.get("id")) and isinstance(c.get("name"), str)
            ):
                raise AnnotationError(
                    f"{shown(self.annotation_file)}: categories[{i}] needs an integer 'id' and a 'name'"
                )
            if c["id"] in cats:
                raise AnnotationError(
                    f"{shown(self.annotation_file)}: duplicate category id {c['id']}"
                )
            cats[c["id"]] = c["name"]
        return cats

    def _annotations(
        self,
        data: dict[str, Any],
        rows: dict[int, int],
        dropped: set[int],
        errors: list[tuple[int, DataError]],
    ) -> Annotations:
        """Structural checks in file order (errors collected with their position)."""
        file, cats = shown(self.annotation_file), self.categories
        out = Annotations()
        seen: set[int] = set()
        for i, a in enumerate(data["annotations"]):
            if (
                type(a) is Row
            ):  # packed while parsing: ids are ints, iscrowd 0/1, has a segmentation
                aid, iid, cid, crowd, group, seg = a
                checked = True
            elif not isinstance(a, dict) or not _is_int(a.get("id")):
                errors.append(
                    (i, AnnotationError(f"{file}: annotations[{i}] needs an integer 'id'"))
                )
                continue
            else:
                aid, iid, cid = a["id"], a.get("image_id"), a.get("category_id")
                crowd, group = a.get("iscrowd", 0), -1
                seg = a.get("segmentation", _NO_SEGMENTATION)
                checked = False
            if aid in seen:
                errors.append((i, AnnotationError(f"{file}: duplicate annotation id {aid}")))
                continue
            seen.add(aid)
            why = None
            if not checked and (not _is_int(iid) or not _is_int(cid) or crowd not in (0, 1)):
                why = "needs integer 'image_id' and 'category_id' and 'iscrowd' 0 or 1"
            elif cid not in cats:
                why = f"unknown category id {cid}"
            elif iid not in rows and iid not in dropped:
                why = f"image id {iid} is not among the images"
            elif seg is _NO_SEGMENTATION:
                why = "no 'segmentation'"
            if why is not None:
                errors.append((i, AnnotationError(f"{file}: annotation {aid}: {why}")))
                continue
            if iid in dropped:  # its image was already reported and skipped
                continue
            out.add(i, aid, rows[iid], cid, crowd, group, seg)
        return out

    # ------------------------------------------------------------------ scan
    def scan(self, class_set: ClassSet | None, bad: BadSampleLog) -> SourceIndex:
        max_image_pixels()  # a bad BLINDKIT_MAX_IMAGE_PIXELS stops here, never skipped per image
        if class_set is None:
            raise DataError(f"{self.name}: CocoInstances needs a class set")
        data, packed = _load(self.annotation_file, pack=True)
        self.categories = self._categories(data)
        targets = class_set.resolve(
            self.categories, source=shown(self.annotation_file), strict=False
        )
        refs, rows, dropped = self._images(data, bad)
        errors: list[tuple[int, DataError]] = []
        anns = self._annotations(data, rows, dropped, errors)
        del data, rows
        index = SourceIndex(
            classes=list(dict.fromkeys(targets.values())), categories=list(self.categories.values())
        )
        builder = IndexBuilder(
            shown(self.annotation_file),
            refs,
            anns,
            packed,
            self.categories,
            set(targets),
            self.min_area,
            self.min_visibility,
            errors,
        )
        builder.run(index)
        if not self.complete:  # an unannotated image may still hold the class
            index.backgrounds = []
        for _, exc in sorted(errors, key=lambda e: e[0]):
            bad.report(exc)
        self._store = builder.store
        nat = np.frombuffer(builder.nat_ids, dtype=np.int64)
        n_order = np.argsort(nat, kind="stable")
        self._nat_ids = nat[n_order].copy()
        ranges = np.frombuffer(builder.nat_range, dtype=np.int64).reshape(-1, 2)
        self._nat_range = ranges[n_order].copy()
        obj = np.frombuffer(builder.obj_ids, dtype=np.int64)
        o_order = np.argsort(obj, kind="stable")
        self._obj_ids = obj[o_order].copy()
        self._obj_rle = np.frombuffer(builder.obj_rle, dtype=np.int64)[o_order].copy()
        return index

    # ------------------------------------------------------------------ loading
    @staticmethod
    def _find(keys: np.ndarray, key: str) -> int | None:
        try:
            v = int(key)
        except ValueError:
            return None
        i = int(np.searchsorted(keys, v))
        return i if i < len(keys) and int(keys[i]) == v else None

    def load_class_mask(self, ref: ImageRef, size: tuple[int, int]) -> Tensor:
        row = self._find(self._nat_ids, ref.image_id)
        if row is None:
            raise MaskError(f"{self.name}: image id {ref.image_id} is not a natural image (Z_c')")
        lo, hi = (int(v) for v in self._nat_range[row])
        if lo == hi:  # every class region was malformed and skipped: nothing certain to mask
            raise MaskError(f"{self.name}: image id {ref.image_id} has no valid class region")
        stated = ref.size or size
        return _decode(mask_utils.merge([self._store.get(s, stated) for s in range(lo, hi)]))

    def load_objects(
        self, ref: ImageRef, objects: Sequence[ObjectRef]
    ) -> list[tuple[Tensor, Tensor]]:
        image = self.load_image(ref)
        size = ref.size or (int(image.shape[1]), int(image.shape[2]))
        out = []
        for obj in objects:
            where = (
                f"{shown(self.annotation_file)}: annotation {obj.object_id} (image {ref.image_id})"
            )
            i = self._find(self._obj_ids, obj.object_id)
            if i is None:
                raise MaskError(f"{where}: not an object of this source's last scan")
            rle = self._store.get(int(self._obj_rle[i]), size)
            out.append(crop_to_mask(image, _decode(rle), where))
        return out
