"""The geometry pass of a COCO scan: Z_c / Z_c', cut-outs and the kept class regions.

Given the structurally valid annotations (:class:`Annotations`, parallel compact arrays),
:class:`IndexBuilder` walks the images once. It rasterises (pycocotools) only what the index
needs: the class-set regions of natural images, and the other regions of those images whose
boxes meet an object that may be cut out (for its visibility). Every other annotation is
checked without rasterising when :func:`~blindkit.data.coco_index.polygon_facts` proves it
covers a pixel, and rasterised otherwise; so the errors are those of a full pass.
"""

from __future__ import annotations

import math
from array import array
from typing import Any, TypeGuard

import numpy as np
from pycocotools import mask as mask_utils

from blindkit.data.coco_index import PackedPolygons, RleStore, polygon_facts
from blindkit.data.errors import AnnotationError, DataError
from blindkit.data.source import ImageRef, ObjectRef, SourceIndex

__all__ = ["Annotations", "IndexBuilder", "segmentation_to_rle"]

Rle = dict[str, Any]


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


class Annotations:
    """The structurally valid annotations of a file, as parallel compact arrays.

    ``pos`` is the position in the file (errors are reported in file order), ``image`` the
    row of the image in the scan's image list, ``group`` the packed polygons (``-1``: the
    segmentation as parsed is in ``raw``).
    """

    def __init__(self) -> None:
        self.pos, self.image, self.group = array("q"), array("q"), array("q")
        self.crowd = array("b")
        self.ids: list[int] = []
        self.cats: list[int] = []
        self.raw: dict[int, Any] = {}

    def add(self, pos: int, aid: int, row: int, cid: int, crowd: Any, group: int, seg: Any) -> None:
        if group < 0:
            self.raw[len(self.ids)] = seg
        self.pos.append(pos)
        self.image.append(row)
        self.group.append(group)
        self.crowd.append(bool(crowd))
        self.ids.append(aid)
        self.cats.append(cid)


class IndexBuilder:
    """One pass over the images of a scan (see the module docstring).

    Args:
        file: the annotation file (for messages).
        refs: the usable images, in file order.
        anns: their structurally valid annotations.
        packed: the packed polygons (``None``: every segmentation is in ``anns.raw``).
        categories: category id -> name.
        targets: the category ids of the class set.
        min_area: smallest mask area of an object to cut out.
        min_visibility: smallest visible share of an object to cut out.
        errors: where ``(position in the file, error)`` pairs are collected.
    """

    def __init__(
        self,
        file: str,
        refs: list[ImageRef],
        anns: Annotations,
        packed: PackedPolygons | None,
        categories: dict[int, str],
        targets: set[int],
        min_area: float,
        min_visibility: float,
        errors: list[tuple[int, DataError]],
    ) -> None:
        self.file, self.refs, self.anns, self.packed = file, refs, anns, packed
        self.categories, self.targets = categories, targets
        self.min_area, self.min_visibility = min_area, min_visibility
        self.errors = errors
        self.store = RleStore()
        self.nat_ids, self.nat_range = array("q"), array("q")
        self.obj_ids, self.obj_rle = array("q"), array("q")
        self.bad_groups: dict[int, tuple[int, str]] = {}
        if packed is not None:
            self.bad_groups = packed.first_errors()
            self._pe, self._ge = packed.poly_end_np.tolist(), packed.group_end_np.tolist()
            self._xy = packed.xy_np
        self._box = np.zeros((0, 4))

    # ------------------------------------------------------------------ one annotation
    def _where(self, k: int, ref: ImageRef) -> str:
        return f"{self.file}: annotation {self.anns.ids[k]} (image {ref.image_id})"

    def _parts(self, k: int, ref: ImageRef) -> list[Rle]:
        """Unmerged RLEs of annotation ``k``: one per polygon, or its one RLE."""
        g = self.anns.group[k]
        h, w = ref.size or (0, 0)
        if g < 0 or self.packed is None:
            return [segmentation_to_rle(self.anns.raw[k], h, w, self._where(k, ref))]
        bad = self.bad_groups.get(g)
        if bad is not None:
            i, what = bad
            where = self._where(k, ref)
            if what == "empty":
                raise AnnotationError(f"{where}: empty segmentation (no polygons)")
            if what == "nan":
                raise AnnotationError(f"{where}: polygon {i} must be a list of finite numbers")
            raise AnnotationError(
                f"{where}: polygon {i} has {self.packed.n_coords(g, i)} coordinates; a polygon "
                "needs an even number, at least 6 (three points)"
            )
        ge, pe, xy = self._ge, self._pe, self._xy
        p0 = ge[g - 1] if g else 0
        a = pe[p0 - 1] if p0 else 0
        polys = []
        for p in range(p0, ge[g]):
            polys.append(xy[a : pe[p]])
            a = pe[p]
        return mask_utils.frPyObjects(polys, h, w)

    def _rle(self, k: int, ref: ImageRef) -> tuple[Rle, float] | None:
        """The merged RLE and area of annotation ``k``, or ``None`` (its error recorded)."""
        try:
            parts = self._parts(k, ref)
            rle = parts[0] if len(parts) == 1 else mask_utils.merge(parts)
            area = float(mask_utils.area(rle))
            if area <= 0:
                raise AnnotationError(f"{self._where(k, ref)}: degenerate segmentation (zero area)")
            return rle, area
        except DataError as exc:
            self.errors.append((self.anns.pos[k], exc))
            return None

    def _check(self, k: int, ref: ImageRef) -> None:
        """Check annotation ``k`` only (the union is empty only when every polygon is)."""
        try:
            if not np.any(mask_utils.area(self._parts(k, ref)) > 0):
                raise AnnotationError(f"{self._where(k, ref)}: degenerate segmentation (zero area)")
        except DataError as exc:
            self.errors.append((self.anns.pos[k], exc))

    def _near(self, k: int, boxes: list[list[float]]) -> bool:
        """Whether annotation ``k`` may meet one of ``boxes`` (yes when it has no vertex box)."""
        g = self.anns.group[k]
        if g < 0 or self.packed is None:
            return True
        bx0, by0, bx1, by1 = self._box[g].tolist()
        if math.isnan(bx0):
            return True
        return any(bx0 < x + w and x < bx1 and by0 < y + h and y < by1 for x, y, w, h in boxes)

    # ------------------------------------------------------------------ the pass
    def _proven(self, hit: np.ndarray, img: np.ndarray) -> np.ndarray:
        """Per annotation: proven to cover a pixel without rasterising (hits are not tried)."""
        packed, anns = self.packed, self.anns
        n = len(anns.ids)
        if packed is None:
            return np.zeros(n, bool)
        group = np.frombuffer(anns.group, dtype=np.int64)
        ge = packed.group_end_np
        wanted = np.zeros(len(ge), bool)
        wanted[group[(group >= 0) & ~hit]] = True
        owner = np.repeat(np.arange(len(ge)), np.diff(ge, prepend=0))
        point, self._box = polygon_facts(packed, packed.valid & wanted[owner])
        hw = np.array([ref.size or (0, 0) for ref in self.refs], dtype=np.float64).reshape(-1, 2)
        px, py = np.full(n, np.nan), np.full(n, np.nan)
        has = group >= 0
        px[has], py[has] = point[group[has], 0], point[group[has], 1]
        h, w = hw[img, 0], hw[img, 1]
        with np.errstate(invalid="ignore"):
            return (px >= 0) & (px <= w - 1) & (py >= 0) & (py <= h - 1)

    def run(self, index: SourceIndex) -> None:
        """Fill ``index`` (backgrounds, naturals, objects) and the kept regions."""
        anns, refs = self.anns, self.refs
        img = np.frombuffer(anns.image, dtype=np.int64)
        hit = np.fromiter((c in self.targets for c in anns.cats), bool, len(anns.cats))
        is_natural = np.zeros(len(refs), bool)
        is_natural[img[hit]] = True
        proven = self._proven(hit, img)
        in_natural = is_natural[img]
        for k in np.flatnonzero(~in_natural & ~proven).tolist():  # checked only
            self._check(k, refs[int(img[k])])
        nat_k = np.flatnonzero(in_natural)
        nat_k = nat_k[np.argsort(img[nat_k], kind="stable")]  # grouped by image, file order
        bounds = np.searchsorted(img[nat_k], np.arange(len(refs) + 1)).tolist()
        nat_k_l, hit_l, proven_l = nat_k.tolist(), hit.tolist(), proven.tolist()
        for r, ref in enumerate(refs):
            if is_natural[r]:
                self._natural(ref, nat_k_l[bounds[r] : bounds[r + 1]], hit_l, proven_l, index)
            else:
                index.backgrounds.append(ref)
        self.store.freeze()

    def _natural(
        self,
        ref: ImageRef,
        ks: list[int],
        hit: list[bool],
        proven: list[bool],
        index: SourceIndex,
    ) -> None:
        index.naturals.append(ref)  # Z_c' even when every hit turns out unusable
        anns = self.anns
        rles: dict[int, Rle] = {}
        areas: dict[int, float] = {}
        hits = [k for k in ks if hit[k]]
        for k in hits:
            res = self._rle(k, ref)
            if res is not None:
                rles[k], areas[k] = res
        at = {k: self.store.add(rles[k]["counts"]) for k in hits if k in rles}
        self.nat_ids.append(int(ref.image_id))
        self.nat_range.extend((len(self.store) - len(at), len(self.store)))
        wanted = [k for k in at if not anns.crowd[k] and areas[k] >= self.min_area]
        boxes = mask_utils.toBbox([rles[k] for k in wanted]).tolist() if wanted else []
        for k in ks:  # the other regions: rasterised only when near a wanted object
            if hit[k]:
                continue
            if wanted and self._near(k, boxes):
                res = self._rle(k, ref)
                if res is not None:
                    rles[k] = res[0]
            elif not proven[k]:
                self._check(k, ref)
        if not wanted:
            return
        keys = list(rles)
        all_boxes = mask_utils.toBbox([rles[k] for k in keys]).tolist()
        for k in wanted:
            if (
                self._visibility(keys.index(k), keys, rles, all_boxes, areas[k])
                < self.min_visibility
            ):
                continue
            self.obj_ids.append(anns.ids[k])
            self.obj_rle.append(at[k])
            cname = self.categories[anns.cats[k]]
            index.objects.append(ObjectRef(ref, str(anns.ids[k]), cname, areas[k]))

    @staticmethod
    def _visibility(
        i: int, keys: list[int], rles: dict[int, Rle], boxes: list[list[float]], area: float
    ) -> float:
        """Share of region ``keys[i]`` (mask area ``area``) not covered by the other regions.

        Only regions whose boxes meet its box can cover it, so only those are merged.
        """
        x, y, w, h = boxes[i]
        others = [
            rles[keys[j]]
            for j, (bx, by, bw, bh) in enumerate(boxes)
            if j != i and bx < x + w and x < bx + bw and by < y + h and y < by + bh
        ]
        if not others:
            return 1.0
        cover = others[0] if len(others) == 1 else mask_utils.merge(others)
        covered = mask_utils.merge([rles[keys[i]], cover], intersect=True)
        return 1.0 - float(mask_utils.area(covered)) / max(area, 1.0)
