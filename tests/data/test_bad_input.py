from __future__ import annotations

import contextlib
import json
import tempfile
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from blindkit.data import BadSampleLog, BlindDataModule, ClassSet, CocoInstances, Overlay
from blindkit.data.class_sets import Car
from blindkit.data.errors import AnnotationError, BadImageError, DataError, EmptySplitError
from blindkit.data.io import read_image, read_rgba
from blindkit.data.masks import read_mask
from blindkit.data.source import HeldOutSplit


def _edit(root: Path, fn) -> None:
    p = root / "annotations.json"
    data = json.loads(p.read_text())
    fn(data)
    p.write_text(json.dumps(data))


def _src(root: Path) -> CocoInstances:
    return CocoInstances(str(root / "annotations.json"), str(root / "images"))


def _dm(root: Path, **kw: Any) -> BlindDataModule:
    kw.setdefault("held_out", HeldOutSplit(0.0))
    return BlindDataModule(
        sources=[_src(root)], class_set=Car(), image_size=32, batch_size=2, augment=False, **kw
    )


def test_corrupt_image_raises_or_is_skipped_once(coco_dir: Path) -> None:
    (coco_dir / "images" / "000000000002.png").write_bytes(b"\x89PNG\r\n\x1a\n broken")
    with pytest.raises(BadImageError, match=r"000000000002\.png: not a readable image"):
        _dm(coco_dir, verify_images=True).setup("fit")
    dm = _dm(coco_dir, on_bad_sample="skip", verify_images=True)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        dm.setup("fit")
    bad = [w for w in rec if "bad sample" in str(w.message)]
    assert len(bad) == 1 and "skipped 1 bad sample(s)" in str(bad[0].message)
    assert "000000000002.png" in str(bad[0].message)
    assert len(dm.train_set) == 2  # backgrounds 3 and 7 remain


def test_missing_image_file(coco_dir: Path) -> None:
    (coco_dir / "images" / "000000000003.png").unlink()
    with pytest.raises(BadImageError, match=r"000000000003\.png: file not found \(image id 3"):
        _src(coco_dir).scan(Car(), BadSampleLog())
    log = BadSampleLog("skip")
    idx = _src(coco_dir).scan(Car(), log)
    assert len(log.skipped) == 1 and sorted(int(r.image_id) for r in idx.backgrounds) == [2, 7]


def test_image_size_differs_from_annotation(coco_dir: Path) -> None:
    cv2.imwrite(str(coco_dir / "images" / "000000000007.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(BadImageError, match=r"000000000007\.png: image is 10x10 but .* says 48x64"):
        _dm(coco_dir, verify_images=True).setup("fit")


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            lambda d: d["annotations"][0].update(image_id=999),
            r"annotation 100: image id 999 is not among",
        ),
        (
            lambda d: d["annotations"][0].update(category_id=77),
            r"annotation 100: unknown category id 77",
        ),
        (
            lambda d: d["annotations"][0].update(segmentation=[]),
            r"annotation 100 \(image 1\): empty segmentation",
        ),
        (
            lambda d: d["annotations"][0].update(segmentation=[[1, 2, 3, 4]]),
            r"annotation 100 .*has 4 coordinates",
        ),
        (
            lambda d: d["annotations"][0].update(segmentation=[[1, 1, 5, 5, 9, 9]]),
            r"annotation 100 .*degenerate segmentation \(zero area\)",
        ),
        (
            lambda d: d["annotations"][0].update(segmentation=[[1, "a", 3, 4, 5, 6]]),
            r"annotation 100 .*finite numbers",
        ),
        (
            lambda d: d["annotations"][0].update(segmentation={"size": [10, 10], "counts": "abc"}),
            r"annotation 100 .*RLE size 10x10 does not match the image 48x64",
        ),
        (lambda d: d["annotations"][0].update(iscrowd=2), r"annotation 100: needs integer"),
        (lambda d: d["images"][0].update(height=-4), r"image id 1 needs positive int height/width"),
        (lambda d: d["images"].append(dict(d["images"][0])), r"duplicate image id 1"),
        (lambda d: d["categories"].append({"id": 3, "name": "x"}), r"duplicate category id 3"),
    ],
)
def test_bad_annotations_name_the_id(coco_dir: Path, edit, match: str) -> None:
    _edit(coco_dir, edit)
    with pytest.raises(AnnotationError, match=match):
        _src(coco_dir).scan(Car(), BadSampleLog())


def test_degenerate_class_polygon_skipped_keeps_image_out_of_backgrounds(coco_dir: Path) -> None:
    _edit(coco_dir, lambda d: d["annotations"][0].update(segmentation=[[1, 1, 5, 5, 9, 9]]))
    log = BadSampleLog("skip")
    idx = _src(coco_dir).scan(Car(), log)
    assert len(log.skipped) == 1
    assert "1" in {r.image_id for r in idx.naturals}  # the image still shows a car
    assert "1" not in {r.image_id for r in idx.backgrounds}
    assert "1" not in {o.image.image_id for o in idx.objects}


def test_class_set_matching_no_image(coco_dir: Path) -> None:
    _edit(coco_dir, lambda d: d["categories"].append({"id": 5, "name": "airplane"}))
    with pytest.raises(EmptySplitError, match="class set 'airplane' matches no usable object"):
        BlindDataModule([_src(coco_dir)], ClassSet(names=["airplane"]), image_size=32).setup("fit")


def test_grayscale_rgba_16bit_images(tmp_path: Path) -> None:
    g = np.tile(np.arange(0, 256, 16, dtype=np.uint8), (4, 1))
    cv2.imwrite(str(tmp_path / "g.png"), g)
    rgba = np.zeros((4, 16, 4), np.uint8)
    rgba[..., 2] = 255  # red in BGR order
    rgba[..., 3] = 128
    cv2.imwrite(str(tmp_path / "rgba.png"), rgba)
    cv2.imwrite(str(tmp_path / "w16.png"), (g.astype(np.uint16) * 257))
    gray = read_image(tmp_path / "g.png")
    assert gray.shape == (3, 4, 16) and torch.equal(gray[0], gray[2]) and gray.max() == 240 / 255
    rgb, alpha = read_rgba(tmp_path / "rgba.png")
    assert rgb.shape == (3, 4, 16) and torch.allclose(rgb[:, 0, 0], torch.tensor([1.0, 0, 0]))
    assert alpha is not None and torch.allclose(alpha, torch.full_like(alpha, 128 / 255))
    assert read_image(tmp_path / "rgba.png").shape == (3, 4, 16)
    w16 = read_image(tmp_path / "w16.png")
    assert torch.allclose(w16, gray, atol=1e-6)
    assert read_mask(tmp_path / "w16.png").sum() == 4 * 8  # values > 0.5


def test_unreadable_files_name_the_file(tmp_path: Path) -> None:
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(BadImageError, match=r"empty\.png: not a readable image"):
        read_image(tmp_path / "empty.png")
    with pytest.raises(BadImageError, match=r"nope\.jpg: file not found"):
        read_image(tmp_path / "nope.jpg")


def test_setup_never_fails_mid_epoch_under_skip(coco_dir: Path) -> None:
    """Bad files of every kind together: setup warns once, then whole epochs run."""
    (coco_dir / "images" / "000000000002.png").write_bytes(b"junk")
    (coco_dir / "images" / "000000000005.png").unlink()
    _edit(
        coco_dir,
        lambda d: d["annotations"].append({**d["annotations"][0], "id": 999, "category_id": 77}),
    )
    dm = _dm(coco_dir, on_bad_sample="skip", overlay=Overlay(seed=0), verify_images=True)
    with pytest.warns(UserWarning, match=r"skipped 3 bad sample\(s\)"):
        dm.setup("fit")
    for batch in dm.train_dataloader():
        out = dm.on_after_batch_transfer(batch, 0)
        assert out["overlay"].shape == (len(batch["image"]), 3, 32, 32)


# ----------------------------------------------------------------- property test
_json = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-3, 70)
    | st.floats(allow_nan=True)
    | st.text(max_size=4),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)
_keys = (
    "id",
    "image_id",
    "category_id",
    "iscrowd",
    "segmentation",
    "file_name",
    "height",
    "width",
    "name",
    "size",
    "counts",
)


@st.composite
def _malformed_coco(draw: st.DrawFn) -> Any:
    base: dict[str, Any] = {
        "images": [{"id": 1, "file_name": "a.png", "height": 8, "width": 8}],
        "categories": [{"id": 3, "name": "car"}],
        "annotations": [
            {
                "id": 5,
                "image_id": 1,
                "category_id": 3,
                "iscrowd": 0,
                "segmentation": [[1, 1, 6, 1, 6, 6, 1, 6]],
            }
        ],
    }
    kind = draw(st.integers(0, 3))
    if kind == 0:
        return draw(_json)  # anything at all
    section = draw(st.sampled_from(["images", "categories", "annotations"]))
    if kind == 1:
        base[section] = draw(_json)
        return base
    entry = base[section][0]
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(_keys))
        if draw(st.booleans()):
            entry[key] = draw(_json)
        else:
            entry.pop(key, None)
    if kind == 3 and section == "annotations":
        entry["segmentation"] = {"size": draw(_json), "counts": draw(_json)}
    return base


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=_malformed_coco(), policy=st.sampled_from(["raise", "skip"]))
def test_malformed_coco_loads_or_raises_own_error(data: Any, policy: str) -> None:
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        cv2.imwrite(str(root / "a.png"), np.zeros((8, 8, 3), np.uint8))
        try:
            text = json.dumps(data)
        except ValueError:
            text = "{bad json"
        (root / "ann.json").write_text(text)
        src = CocoInstances(str(root / "ann.json"), str(root), min_area=0, min_visibility=0)
        try:
            idx = src.scan(Car(), BadSampleLog(policy))  # type: ignore[arg-type]
        except DataError:
            return
        for ref in idx.naturals:
            with contextlib.suppress(DataError):
                src.load_natural(ref)
