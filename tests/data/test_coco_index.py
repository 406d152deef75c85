"""The compact COCO scan equals a plain dense reference (the behaviour before it) on small data."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import torch
from pycocotools import mask as mask_utils

from blindkit.data import BadSampleLog, CocoInstances
from blindkit.data.class_sets import ClassSet
from blindkit.data.coco_index import parse_instances
from blindkit.data.errors import AnnotationError, DataError

H, W = 40, 56
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")  # pycocotools vs NumPy 2
CATS = [{"id": 1, "name": "person"}, {"id": 3, "name": "car"}, {"id": 5, "name": "dog"}]


def _polygon(rng: np.random.Generator) -> list[float]:
    kind = rng.integers(0, 10)
    if kind == 0:  # collinear: zero area
        x, y = rng.uniform(0, W - 1), rng.uniform(0, H - 1)
        return [x, y, x + 3, y + 3, x + 6, y + 6]
    if kind == 1:  # a sliver or a speck: often no pixel
        x, y = rng.uniform(0, W - 2), rng.uniform(0, H - 2)
        return [x, y, x + 0.4, y + 0.1, x + 0.2, y + 0.5]
    n = int(rng.integers(3, 12))
    cx, cy, r = rng.uniform(0, W), rng.uniform(0, H), rng.uniform(1.5, 20)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    rad = r * rng.uniform(0.3, 1.0, n)
    pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1)  # may leave the image
    return np.round(pts, 2).reshape(-1).tolist()


def _crowd(rng: np.random.Generator, compressed: bool) -> dict[str, Any]:
    m = np.zeros((H, W), np.uint8, order="F")
    y0, x0 = int(rng.integers(0, H - 8)), int(rng.integers(0, W - 8))
    m[y0 : y0 + int(rng.integers(2, 20)), x0 : x0 + int(rng.integers(2, 20))] = 1
    rle = mask_utils.encode(m)
    if compressed:
        return {"size": [H, W], "counts": rle["counts"].decode("ascii")}
    flat = m.flatten(order="F")
    edges = np.flatnonzero(np.diff(flat)) + 1
    counts = np.diff(np.concatenate([[0], edges, [flat.size]])).tolist()
    return {"size": [H, W], "counts": ([0] if flat[0] else []) + counts}


def _write(root: Path, seed: int, n_images: int = 14) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True, exist_ok=True)
    images, anns, aid = [], [], 10
    for i in range(n_images):
        name = f"{i}.png"
        cv2.imwrite(str(root / "images" / name), rng.integers(0, 255, (H, W, 3), dtype=np.uint8))
        images.append({"id": i + 1, "file_name": name, "height": H, "width": W})
        for _ in range(int(rng.integers(0, 7))):
            crowd = int(rng.random() < 0.15)
            seg: Any = (
                _crowd(rng, bool(rng.integers(0, 2)))
                if crowd
                else [_polygon(rng) for _ in range(int(rng.integers(1, 4)))]
            )
            cid = int(rng.choice([1, 3, 5]))
            anns.append(
                {
                    "id": aid,
                    "image_id": i + 1,
                    "category_id": cid,
                    "iscrowd": crowd,
                    "segmentation": seg,
                }
            )
            aid += 1
    data = {"images": images, "annotations": anns, "categories": CATS}
    (root / "ann.json").write_text(json.dumps(data))
    return data


def _reference(
    data: dict[str, Any], targets: set[int], min_area: float, min_vis: float
) -> tuple[list[str], list[str], list[tuple[str, str, float]], dict[str, np.ndarray], list[int]]:
    """The scan as a plain loop with dense masks: Z_c, Z_c', objects, class masks, bad ids."""
    from blindkit.data.coco import segmentation_to_rle

    per_image: dict[int, list[tuple[dict[str, Any], np.ndarray | None]]] = {}
    bad = []
    for a in data["annotations"]:
        try:
            rle = segmentation_to_rle(a["segmentation"], H, W, "ref")
            m: np.ndarray | None = mask_utils.decode(rle).astype(bool)
        except AnnotationError:
            m, _ = None, bad.append(a["id"])
        per_image.setdefault(a["image_id"], []).append((a, m))
    backgrounds, naturals, objects, masks = [], [], [], {}
    for im in data["images"]:
        anns = per_image.get(im["id"], [])
        hits = [(a, m) for a, m in anns if a["category_id"] in targets]
        if not hits:
            backgrounds.append(str(im["id"]))
            continue
        naturals.append(str(im["id"]))
        valid = [(a, m) for a, m in hits if m is not None]
        if valid:
            masks[str(im["id"])] = np.logical_or.reduce([m for _, m in valid])
        for a, m in valid:
            if a["iscrowd"]:
                continue
            area = float(m.sum())
            others = [o for b, o in anns if o is not None and b["id"] != a["id"]]
            cover = np.logical_or.reduce(others) if others else np.zeros_like(m)
            vis = 1.0 - float((m & cover).sum()) / max(area, 1.0)
            if area >= min_area and vis >= min_vis:
                objects.append((str(im["id"]), str(a["id"]), area))
    return backgrounds, naturals, objects, masks, bad


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("names", [["car"], ["person", "dog"]])
def test_index_equals_the_dense_reference(tmp_path: Path, seed: int, names: list[str]) -> None:
    data = _write(tmp_path, seed)
    targets = {c["id"] for c in CATS if c["name"] in names}
    bg, nat, objs, masks, bad = _reference(data, targets, 12.0, 0.6)
    src = CocoInstances(str(tmp_path / "ann.json"), str(tmp_path / "images"), 12.0, 0.6)
    log = BadSampleLog("skip")
    idx = src.scan(ClassSet(names=names), log)
    assert [r.image_id for r in idx.backgrounds] == bg
    assert [r.image_id for r in idx.naturals] == nat
    assert [(o.image.image_id, o.object_id, o.area) for o in idx.objects] == objs
    assert len(log.skipped) == len(bad) and all(
        f"annotation {aid} " in m for aid, m in zip(bad, log.skipped, strict=True)
    )
    for ref in idx.naturals:
        if ref.image_id in masks:
            got = src.load_class_mask(ref, (H, W))
            assert torch.equal(got[0].bool(), torch.from_numpy(masks[ref.image_id]))
        else:
            with pytest.raises(DataError, match="no valid class region"):
                src.load_class_mask(ref, (H, W))
    if bad:  # under "raise", the first bad annotation in file order is the error
        with pytest.raises(AnnotationError, match=rf"annotation {bad[0]} "):
            src.scan(ClassSet(names=names), BadSampleLog())


def test_unusual_shapes_take_the_plain_path_with_the_same_messages(tmp_path: Path) -> None:
    """Bools, strings, NaN and nested annotation-like objects: one error each, as before."""
    data = _write(tmp_path, 5, n_images=3)
    base = {"image_id": 1, "category_id": 3, "iscrowd": 0}
    data["annotations"] += [
        {**base, "id": 900, "segmentation": [[1, True, 5, 1, 5, 5]]},
        {**base, "id": 901, "segmentation": [[1, "2", 5, 1, 5, 5]]},
        {**base, "id": 902, "segmentation": [[1, float("nan"), 5, 1, 5, 5]]},
        {**base, "id": 903, "segmentation": [[1, 1, 5, 1, 5]]},
        {**base, "id": 904, "segmentation": []},
        {
            **base,
            "id": 905,
            "segmentation": {**base, "id": 1, "segmentation": [[1, 1, 9, 1, 9, 9]]},
        },
    ]
    (tmp_path / "ann.json").write_text(json.dumps(data))
    doc, packed = parse_instances((tmp_path / "ann.json").read_text())
    assert packed is None and all(isinstance(a, dict) for a in doc["annotations"])  # fell back
    log = BadSampleLog("skip")
    CocoInstances(str(tmp_path / "ann.json"), str(tmp_path / "images")).scan(
        ClassSet(names=["car"]), log
    )
    mine = [m for m in log.skipped if any(f"annotation {i} " in m for i in range(900, 906))]
    assert len(mine) == 6
    assert "polygon 0 must be a list of finite numbers" in mine[0]
    assert "polygon 0 must be a list of finite numbers" in mine[1]
    assert "polygon 0 must be a list of finite numbers" in mine[2]
    assert "polygon 0 has 5 coordinates" in mine[3]
    assert "empty segmentation" in mine[4]
    assert "RLE 'size' must be [height, width]" in mine[5]
    data["annotations"].pop()  # without the nested one, the same file is packed
    (tmp_path / "ann.json").write_text(json.dumps(data))
    assert parse_instances((tmp_path / "ann.json").read_text())[1] is not None
    log2 = BadSampleLog("skip")
    CocoInstances(str(tmp_path / "ann.json"), str(tmp_path / "images")).scan(
        ClassSet(names=["car"]), log2
    )
    assert log2.skipped == [m for m in log.skipped if "annotation 905 " not in m]
