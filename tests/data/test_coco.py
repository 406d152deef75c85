from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from pycocotools import mask as mask_utils

from blindkit.data import BadSampleLog, ClassSet, CocoInstances
from blindkit.data.class_sets import Car, Vehicles
from blindkit.data.coco import segmentation_to_rle
from blindkit.data.errors import AnnotationError, ClassSetError


def _src(root: Path, **kw) -> CocoInstances:
    return CocoInstances(str(root / "annotations.json"), str(root / "images"), **kw)


def _ids(refs) -> list[int]:
    return sorted(int(r.image_id) for r in refs)


def test_split_counts_crowd_as_presence(coco_dir: Path) -> None:
    idx = _src(coco_dir).scan(Car(), BadSampleLog())
    assert _ids(idx.naturals) == [1, 4, 5, 6]  # 4 holds only a crowd car: still Z_c'
    assert _ids(idx.backgrounds) == [2, 3, 7]
    assert not set(_ids(idx.naturals)) & set(_ids(idx.backgrounds))
    assert idx.classes == ["car"]


def test_cutout_filters_and_no_crowd(coco_dir: Path) -> None:
    default = _src(coco_dir).scan(Car(), BadSampleLog())
    # 5's car is 4x4 (< min_area 256), 6's car is 80 % covered by a person (visibility 0.2)
    assert [int(o.image.image_id) for o in default.objects] == [1]
    loose = _src(coco_dir, min_area=0, min_visibility=0).scan(Car(), BadSampleLog())
    assert sorted(int(o.image.image_id) for o in loose.objects) == [1, 5, 6]  # never 4 (crowd)
    mid = _src(coco_dir, min_area=0, min_visibility=0.19).scan(Car(), BadSampleLog())
    assert sorted(int(o.image.image_id) for o in mid.objects) == [1, 5, 6]
    strict = _src(coco_dir, min_area=0, min_visibility=0.21).scan(Car(), BadSampleLog())
    assert sorted(int(o.image.image_id) for o in strict.objects) == [1, 5]


def test_group_class_set_and_masks(coco_dir: Path) -> None:
    src = _src(coco_dir, min_area=0, min_visibility=0)
    idx = src.scan(Vehicles(), BadSampleLog())
    assert _ids(idx.naturals) == [1, 4, 5, 6] and sorted(idx.classes) == ["car", "truck"]
    ref4 = next(r for r in idx.naturals if r.image_id == "4")
    image, mask = src.load_natural(ref4)
    assert image.shape == (3, 48, 64) and mask.shape == (1, 48, 64)
    assert mask.sum() == 20 * 55  # the crowd region is masked in a natural image
    ref5 = next(r for r in idx.naturals if r.image_id == "5")
    m5 = src.load_natural(ref5)[1]
    assert m5[0, 20, 20] == 1 and m5[0, 32, 52] == 1  # truck and the tiny car
    objs = [o for o in idx.objects if o.image == ref5]
    crops = src.load_objects(ref5, objs)
    sizes = sorted(tuple(m.shape[1:]) for _, m in crops)
    assert sizes == [(4, 4), (35, 40)]
    for rgb, m in crops:
        assert rgb.shape[1:] == m.shape[1:] and m.max() == 1


def test_cutout_pixels_come_from_the_object(coco_dir: Path) -> None:
    src = _src(coco_dir)
    idx = src.scan(Car(), BadSampleLog())
    (obj,) = idx.objects
    ((rgb, m),) = src.load_objects(obj.image, [obj])
    inside = rgb[:, m[0] > 0]
    # cars were painted pure red (BGR 0,0,255) into the image
    assert torch.allclose(inside.mean(1), torch.tensor([1.0, 0.0, 0.0]), atol=0.02)


def test_rle_variants_agree() -> None:
    h, w = 10, 12
    m = np.zeros((h, w), np.uint8)
    m[2:6, 3:9] = 1
    enc = mask_utils.encode(np.asfortranarray(m))
    compressed = {"size": [h, w], "counts": enc["counts"].decode()}
    flat = m.flatten(order="F")
    counts, cur, run = [], 0, 0
    for v in flat:
        if v != cur:
            counts.append(run)
            cur, run = v, 0
        run += 1
    counts.append(run)
    uncompressed = {"size": [h, w], "counts": counts}
    poly = [[3, 2, 8.99, 2, 8.99, 5.99, 3, 5.99]]
    areas = [
        float(mask_utils.area(segmentation_to_rle(s, h, w, "t")))
        for s in (compressed, uncompressed)
    ]
    assert areas == [24.0, 24.0]
    assert float(mask_utils.area(segmentation_to_rle(poly, h, w, "t"))) > 0


def test_unknown_class_lists_categories(coco_dir: Path) -> None:
    with pytest.raises(
        ClassSetError, match=r"'bicycle' matches none of the categories: person \(1\), car \(3\)"
    ):
        _src(coco_dir).scan(ClassSet(names=["bicycle"]), BadSampleLog())
    with pytest.raises(ClassSetError, match="matches none"):
        _src(coco_dir).scan(ClassSet(ids=[99]), BadSampleLog())
    # a typo next to a valid name is caught across the datamodule's sources
    from blindkit.data import BlindDataModule

    dm = BlindDataModule([_src(coco_dir)], ClassSet(names=["car", "bicycle"]), image_size=32)
    with pytest.raises(
        ClassSetError,
        match=r"'bicycle' is in none of the sources; their classes are annotations: person, car, truck, dog",
    ):
        dm.setup("fit")


def test_resolve_by_id_and_normalised_name(coco_dir: Path) -> None:
    idx = _src(coco_dir).scan(ClassSet(ids=[18]), BadSampleLog())
    assert _ids(idx.naturals) == [2, 7]
    idx = _src(coco_dir).scan(ClassSet(names=["Dog"]), BadSampleLog())
    assert _ids(idx.naturals) == [2, 7]


def test_top_level_errors(tmp_path: Path) -> None:
    p = tmp_path / "a.json"
    with pytest.raises(AnnotationError, match="annotation file not found"):
        CocoInstances(str(p), str(tmp_path)).scan(Car(), BadSampleLog())
    p.write_text("[1, 2]")
    with pytest.raises(AnnotationError, match="a COCO file is a JSON object"):
        CocoInstances(str(p), str(tmp_path)).scan(Car(), BadSampleLog())
    p.write_text(json.dumps({"images": [], "annotations": {}, "categories": []}))
    with pytest.raises(AnnotationError, match="'annotations' must be a list"):
        CocoInstances(str(p), str(tmp_path)).scan(Car(), BadSampleLog())
