from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from blindkit.data import BadSampleLog, ClassSet, CutoutFolder, ImageFolder, MaskFolder
from blindkit.data.errors import BadImageError, ClassSetError, EmptySplitError, MaskError


def test_mask_folder_split_and_masks(mask_dir: Path) -> None:
    src = MaskFolder(str(mask_dir / "img"), str(mask_dir / "mask"))
    idx = src.scan(ClassSet(names=["eye_g"]), BadSampleLog())
    assert sorted(r.image_id for r in idx.naturals) == ["0", "2", "4"]
    assert sorted(r.image_id for r in idx.backgrounds) == ["1", "3", "5"]
    assert len(idx.objects) == 3 and {o.class_name for o in idx.objects} == {"eye_g"}
    image, mask = src.load_natural(idx.naturals[0])
    assert image.shape == (3, 32, 32) and mask.sum() == 6 * 20
    ((rgb, m),) = src.load_objects(idx.naturals[0], [idx.objects[0]])
    assert m.shape == (1, 6, 20) and rgb.shape == (3, 6, 20)
    both = src.scan(ClassSet(names=["eye_g", "hat"]), BadSampleLog())
    assert sorted(r.image_id for r in both.naturals) == ["0", "1", "2", "4"]


def test_mask_folder_unknown_class_lists_found_classes(mask_dir: Path) -> None:
    with pytest.raises(
        ClassSetError,
        match=r"'glasses' matches none of the categories: eye_g \(0\), hat \(1\), skin \(2\)",
    ):
        MaskFolder(str(mask_dir / "img"), str(mask_dir / "mask")).scan(
            ClassSet(names=["glasses"]), BadSampleLog()
        )


def test_mask_folder_wrong_size(mask_dir: Path) -> None:
    cv2.imwrite(str(mask_dir / "mask" / "0" / "00002_eye_g.png"), np.full((16, 16), 255, np.uint8))
    src = MaskFolder(str(mask_dir / "img"), str(mask_dir / "mask"))
    idx = src.scan(ClassSet(names=["eye_g"]), BadSampleLog())
    ref = next(r for r in idx.naturals if r.image_id == "2")
    with pytest.raises(MaskError, match=r"00002_eye_g\.png: mask is 16x16 but its image is 32x32"):
        src.load_natural(ref)
    resized = MaskFolder(str(mask_dir / "img"), str(mask_dir / "mask"), resize_masks=True)
    resized.scan(ClassSet(names=["eye_g"]), BadSampleLog())
    assert resized.load_natural(ref)[1].shape == (1, 32, 32)


def test_mask_folder_bad_names_and_orphans(mask_dir: Path) -> None:
    cv2.imwrite(str(mask_dir / "mask" / "nounderscore.png"), np.zeros((32, 32), np.uint8))
    cv2.imwrite(str(mask_dir / "mask" / "00077_eye_g.png"), np.zeros((32, 32), np.uint8))
    src = MaskFolder(str(mask_dir / "img"), str(mask_dir / "mask"))
    with pytest.raises(
        MaskError,
        match=r"(nounderscore\.png: mask name is not <id>_<class>|00077_eye_g\.png: names image id 00077)",
    ):
        src.scan(ClassSet(names=["eye_g"]), BadSampleLog())
    log = BadSampleLog("skip")
    idx = src.scan(ClassSet(names=["eye_g"]), log)
    assert len(log.skipped) == 2 and any("names image id 00077" in m for m in log.skipped)
    assert any("nounderscore.png: mask name is not" in m for m in log.skipped)
    assert len(idx.naturals) == 3


def test_cutout_folder_classes(cutout_dir: Path) -> None:
    src = CutoutFolder(str(cutout_dir))
    idx = src.scan(ClassSet(names=["car"]), BadSampleLog())
    assert len(idx.objects) == 3 and not idx.backgrounds and not idx.naturals
    ((rgb, m),) = src.load_objects(idx.objects[0].image, [idx.objects[0]])
    assert m.shape == (1, 12, 24) and torch.allclose(rgb[:, 0, 0], torch.tensor([1.0, 0, 0]))
    assert len(src.scan(ClassSet(names=["car", "person"]), BadSampleLog()).objects) == 5
    with pytest.raises(ClassSetError, match="matches none"):
        src.scan(ClassSet(names=["dog"]), BadSampleLog())


def test_cutout_folder_flat_and_bad_alpha(tmp_path: Path) -> None:
    root = tmp_path / "flat"
    root.mkdir()
    ok = np.zeros((10, 10, 4), np.uint8)
    ok[2:8, 2:8] = 255
    cv2.imwrite(str(root / "a.png"), ok)
    cv2.imwrite(str(root / "rgb.png"), np.zeros((10, 10, 3), np.uint8))
    cv2.imwrite(str(root / "empty.png"), np.zeros((10, 10, 4), np.uint8))
    src = CutoutFolder(str(root), class_name="hat")
    idx = src.scan(ClassSet(names=["hat"]), BadSampleLog())
    assert {o.class_name for o in idx.objects} == {"hat"} and len(idx.objects) == 3
    by_name = {Path(o.image.path).name: o for o in idx.objects}
    with pytest.raises(BadImageError, match=r"rgb\.png: cut-out has no alpha channel"):
        src.load_objects(by_name["rgb.png"].image, [by_name["rgb.png"]])
    with pytest.raises(BadImageError, match=r"empty\.png: cut-out alpha covers 0 pixels"):
        src.load_objects(by_name["empty.png"].image, [by_name["empty.png"]])


def test_image_folder(image_dir: Path, tmp_path: Path) -> None:
    idx = ImageFolder(str(image_dir)).scan(None, BadSampleLog())
    assert len(idx.backgrounds) == 6 and idx.backgrounds[0].key == "s0/0.png"
    with pytest.raises(EmptySplitError, match="no images"):
        ImageFolder(str(image_dir), recursive=False).scan(None, BadSampleLog())
    (tmp_path / "empty").mkdir()
    with pytest.raises(EmptySplitError, match="no images"):
        ImageFolder(str(tmp_path / "empty")).scan(None, BadSampleLog())
