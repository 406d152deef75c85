"""Compact reading of COCO instance files, for full COCO (118k images, 860k instances).

``json.loads`` of COCO train2017 builds ~45 million Python floats (over 2 GiB) before a single
annotation is looked at. :func:`parse_instances` instead packs every annotation that has the
usual shape into a :class:`Row` as the parser meets it, moving its polygons into one flat
``float64`` buffer (:class:`PackedPolygons`), so the parse holds the text, that buffer and one
small tuple per annotation. Anything of another shape is kept as parsed and goes through the
ordinary checks, so messages stay the same.

:class:`RleStore` keeps the masks a source needs after its scan (the class regions of its
natural images) as compressed RLE in one byte buffer with offsets: no Python object per
instance.
"""

from __future__ import annotations

import json
import warnings
from array import array
from typing import Any

import numpy as np

__all__ = ["PackedPolygons", "RleStore", "Row", "parse_instances", "polygon_facts"]

_NUM = frozenset((float, int))
_I64 = 2**63


class Row(tuple):
    """A packed annotation: ``(id, image_id, category_id, iscrowd, group, raw_segmentation)``.

    ``group`` is the index of its polygons in :class:`PackedPolygons` (``-1`` when the
    segmentation was kept as parsed in ``raw_segmentation``). The ids are ints that fit in
    int64, ``iscrowd`` is 0 or 1 and a segmentation is present: the structural checks that
    such an annotation passes without looking.
    """

    __slots__ = ()


class PackedPolygons:
    """Polygons of every packed annotation in flat arrays, and the parser hook that fills them.

    Attributes:
        xy: all coordinates, ``float64``.
        poly_end: end offset in ``xy`` of each polygon.
        group_end: end offset in ``poly_end`` of each annotation's polygon list.
        rows: how many :class:`Row` the hook made.
    """

    def __init__(self) -> None:
        self.xy = array("d")
        self.poly_end = array("q")
        self.group_end = array("q")
        self.rows = 0

    def hook(self, d: dict[str, Any]) -> Any:
        """``object_hook`` for ``json.loads``: pack annotation-shaped objects into rows."""
        if "segmentation" not in d:
            return d
        aid, iid, cid = d.get("id"), d.get("image_id"), d.get("category_id")
        crowd = d.get("iscrowd", 0)
        if (
            type(aid) is not int
            or type(iid) is not int
            or type(cid) is not int
            or not (-_I64 <= aid < _I64 and -_I64 <= iid < _I64)
            or crowd not in (0, 1)
        ):
            return d
        seg = d["segmentation"]
        group = -1
        if type(seg) is list:
            n_xy, n_poly = len(self.xy), len(self.poly_end)
            try:
                for poly in seg:
                    if type(poly) is not list or not set(map(type, poly)) <= _NUM:
                        raise TypeError
                    self.xy.extend(poly)
                    self.poly_end.append(len(self.xy))
            except (TypeError, OverflowError):  # checked one by one later, as parsed
                del self.xy[n_xy:]
                del self.poly_end[n_poly:]
            else:
                self.group_end.append(len(self.poly_end))
                group, seg = len(self.group_end) - 1, None
        self.rows += 1
        return Row((aid, iid, cid, crowd, group, seg))

    def freeze(self) -> None:
        """Turn the buffers into NumPy arrays (views, no copy) once parsing is done."""
        self.xy_np = np.frombuffer(self.xy, dtype=np.float64)
        self.poly_end_np = np.frombuffer(self.poly_end, dtype=np.int64)
        self.group_end_np = np.frombuffer(self.group_end, dtype=np.int64)

    def polygons(self, group: int) -> list[np.ndarray]:
        """The polygons of a group as ``float64`` views."""
        ge, pe = self.group_end_np, self.poly_end_np
        p0 = int(ge[group - 1]) if group else 0
        out = []
        for p in range(p0, int(ge[group])):
            a = int(pe[p - 1]) if p else 0
            out.append(self.xy_np[a : int(pe[p])])
        return out

    def first_errors(self) -> dict[int, tuple[int, str]]:
        """Groups whose polygons break the rules: ``group -> (polygon index, what)``.

        ``what`` is ``"nan"`` (a coordinate is not finite) or ``"len"`` (fewer than 6
        coordinates, or an odd number); groups without any polygon map to ``(-1, "empty")``.
        Checked for all groups at once; only bad groups appear. Sets ``valid`` (per polygon).
        """
        pe, ge = self.poly_end_np, self.group_end_np
        n = np.diff(pe, prepend=0)
        code = np.where((n < 6) | (n % 2 == 1), 2, 0).astype(np.int8)
        bad_pos = np.flatnonzero(~np.isfinite(self.xy_np))
        if bad_pos.size:  # a number check comes before the length check, as one by one
            code[np.searchsorted(pe, bad_pos, side="right")] = 1
        self.valid = code == 0
        if not len(ge):
            return {}
        g_start = np.concatenate([[0], ge[:-1]]).astype(np.int64)
        cum = np.concatenate([[0], np.cumsum(code > 0)])
        out: dict[int, tuple[int, str]] = {}
        for g in np.flatnonzero((cum[ge] - cum[g_start] > 0) | (ge == g_start)).tolist():
            a, b = int(g_start[g]), int(ge[g])
            if a == b:
                out[g] = (-1, "empty")
                continue
            p = a + int(np.flatnonzero(code[a:b])[0])
            out[g] = (p - a, "nan" if code[p] == 1 else "len")
        return out

    def n_coords(self, group: int, polygon: int) -> int:
        """How many coordinates polygon ``polygon`` of ``group`` has."""
        ge, pe = self.group_end_np, self.poly_end_np
        p = (int(ge[group - 1]) if group else 0) + polygon
        return int(pe[p]) - (int(pe[p - 1]) if p else 0)


def parse_instances(text: str) -> tuple[Any, PackedPolygons | None]:
    """Parse a COCO file's text, packing annotations (see :class:`PackedPolygons`).

    Returns the parsed document and the packed polygons, or ``(document, None)`` when the
    document is of a shape the packing cannot vouch for (a packed row outside the top level of
    ``annotations``); it was then parsed again plainly.

    Raises:
        ValueError, RecursionError: not JSON (as ``json.loads``).
    """
    packed = PackedPolygons()
    data = json.loads(text, object_hook=packed.hook)
    anns = data.get("annotations") if isinstance(data, dict) else None
    found = sum(type(a) is Row for a in anns) if isinstance(anns, list) else 0
    if found != packed.rows:
        return json.loads(text), None
    packed.freeze()
    return data, packed


class RleStore:
    """Compressed RLE masks in one byte buffer (``add`` while building, then ``freeze``)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._end = array("q")
        self.data: np.ndarray = np.zeros(0, np.uint8)
        self.end: np.ndarray = np.zeros(0, np.int64)

    def __len__(self) -> int:
        return len(self.end) if len(self.end) else len(self._end)

    def add(self, counts: bytes) -> int:
        """Append one RLE's compressed counts; returns its index."""
        self._buf += counts
        self._end.append(len(self._buf))
        return len(self._end) - 1

    def freeze(self) -> None:
        """Move the buffers into NumPy arrays (compact, picklable)."""
        self.data = np.frombuffer(bytes(self._buf), dtype=np.uint8)
        self.end = np.array(self._end, dtype=np.int64)
        self._buf, self._end = bytearray(), array("q")

    def get(self, i: int, size: tuple[int, int]) -> dict[str, Any]:
        """RLE ``i`` as pycocotools takes it, for an image of ``size`` = (H, W)."""
        a = int(self.end[i - 1]) if i else 0
        return {"size": [size[0], size[1]], "counts": self.data[a : int(self.end[i])].tobytes()}

    @property
    def nbytes(self) -> int:
        """Bytes held."""
        return int(self.data.nbytes + self.end.nbytes)


def polygon_facts(
    packed: PackedPolygons, valid: np.ndarray, chunk: int = 1 << 18
) -> tuple[np.ndarray, np.ndarray]:
    """Per polygon group: a proof that it covers a pixel, and a box that holds its pixels.

    A group is *proven* non-empty when one of its polygons holds an integer point that lies
    inside it (even-odd rule, as pycocotools fills) at least 2 px away from every edge and
    inside the image box given later; pycocotools' rasteriser moves edges by well under a pixel,
    so that pixel is on. Groups that are not proven are rasterised exactly by the caller.

    Args:
        packed: the polygons.
        valid: per polygon, whether it has an even number (>= 6) of finite coordinates.
        chunk: polygons per vectorised step (bounds the temporary memory).

    Returns:
        ``point`` ``(G, 2)`` float: the proving point per group (NaN where none), and ``box``
        ``(G, 4)`` float ``x0, y0, x1, y1`` (exclusive, pixels, 1 px margin) of its vertices.
    """
    pe, ge, xy = packed.poly_end_np, packed.group_end_np, packed.xy_np
    n_poly = len(pe)
    starts = np.concatenate([[0], pe[:-1]]).astype(np.int64)
    poly_point = np.full((n_poly, 2), np.nan)
    poly_box = np.full((n_poly, 4), np.nan)
    for c0 in range(0, n_poly, chunk):
        polys = np.flatnonzero(valid[c0 : c0 + chunk]) + c0
        if not polys.size:
            continue
        nv = (pe[polys] - starts[polys]) // 2
        first = np.concatenate([[0], np.cumsum(nv)[:-1]])
        pid = np.repeat(np.arange(polys.size), nv)
        k = np.arange(int(nv.sum())) - first[pid]
        base = starts[polys][pid] + 2 * k
        x, y = xy[base], xy[base + 1]
        nxt = np.arange(x.size) + 1
        nxt[first + nv - 1] = first  # each polygon closes on its first vertex
        x2, y2 = x[nxt], y[nxt]
        px = np.rint(np.add.reduceat(x, first) / nv)
        py = np.rint(np.add.reduceat(y, first) / nv)
        qx, qy = px[pid], py[pid]
        with np.errstate(divide="ignore", invalid="ignore"):
            cross = ((y > qy) != (y2 > qy)) & (qx < (x2 - x) * (qy - y) / (y2 - y) + x)
            dx, dy = x2 - x, y2 - y
            t = np.clip(((qx - x) * dx + (qy - y) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
        t = np.where(np.isfinite(t), t, 0.0)
        d2 = (x + t * dx - qx) ** 2 + (y + t * dy - qy) ** 2
        inside = (np.add.reduceat(cross.astype(np.int64), first) % 2 == 1) & (
            np.minimum.reduceat(d2, first) >= 4.0
        )
        poly_point[polys[inside], 0], poly_point[polys[inside], 1] = px[inside], py[inside]
        poly_box[polys, 0] = np.floor(np.minimum.reduceat(x, first)) - 1
        poly_box[polys, 1] = np.floor(np.minimum.reduceat(y, first)) - 1
        poly_box[polys, 2] = np.ceil(np.maximum.reduceat(x, first)) + 2
        poly_box[polys, 3] = np.ceil(np.maximum.reduceat(y, first)) + 2
    n_group = len(ge)
    point = np.full((n_group, 2), np.nan)
    box = np.full((n_group, 4), np.nan)
    g_start = np.concatenate([[0], ge[:-1]]).astype(np.int64)
    nonempty = np.flatnonzero(ge > g_start)
    if nonempty.size:
        gs = g_start[nonempty]
        with warnings.catch_warnings():  # all-NaN groups (invalid polygons) stay NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            for j, red in ((0, np.fmin), (1, np.fmin), (2, np.fmax), (3, np.fmax)):
                box[nonempty, j] = red.reduceat(poly_box[:, j], gs)
        # the first proven polygon of each group gives its point
        has = ~np.isnan(poly_point[:, 0])
        proven_idx = np.flatnonzero(has)
        owner = np.searchsorted(ge, proven_idx, side="right")
        _, first_of = np.unique(owner, return_index=True)
        point[owner[first_of]] = poly_point[proven_idx[first_of]]
    return point, box
