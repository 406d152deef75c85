"""Mask encodings (issue 13 item 6): every documented encoding reads correctly, per-instance
files and instance-id images split into cut-outs, and anything else is refused naming the file
and the values found -- an object never silently disappears."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from blindkit.data import ClassSet, MaskFolder
from blindkit.data.errors import MaskError
from blindkit.data.folders import split_mask_name
from blindkit.data.masks import read_mask, read_mask_labels
from blindkit.data.source import BadSampleLog
from blindkit.recipe import RecipeError
from blindkit.recipe_check import check_recipe


def palette_png(path: Path, index: np.ndarray, palette: list[tuple[int, int, int]]) -> Path:
    """Write an 8-bit palette PNG by hand (OpenCV cannot write one)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    h, w = index.shape
    raw = b"".join(b"\x00" + bytes(row) for row in index.astype(np.uint8))
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 3, 0, 0, 0))
        + chunk(b"PLTE", bytes(np.array(palette, np.uint8).ravel()))
        + chunk(b"IDAT", zlib.compress(raw))
        + chunk(b"IEND", b"")
    )
    return path


def _blobs() -> np.ndarray:
    """Two separate 3x3 blobs labelled 1 and 2 on a 12x12 canvas."""
    ids = np.zeros((12, 12), np.uint8)
    ids[1:4, 1:4], ids[7:10, 6:9] = 1, 2
    return ids


@pytest.mark.parametrize(
    ("name", "dtype", "on"),
    [
        ("0-1", np.uint8, 1),
        ("0-255", np.uint8, 255),
        ("0-65535", np.uint16, 65535),
        ("0-7", np.uint8, 7),
        ("16bit-0-1", np.uint16, 1),
    ],
)
def test_binary_encodings_read_the_same_object(
    tmp_path: Path, name: str, dtype: type, on: int
) -> None:
    m = np.zeros((12, 12), dtype)
    m[2:6, 3:8] = on
    cv2.imwrite(str(tmp_path / f"{name}.png"), m)
    got = read_mask(tmp_path / f"{name}.png")
    assert got.shape == (1, 12, 12) and int(got.sum()) == 20 and got[0, 2, 3] == 1


def test_soft_mask_is_thresholded_at_half_scale(tmp_path: Path) -> None:
    m = np.zeros((8, 8), np.uint8)
    m[2:6, 2:6] = 255
    m[2, 2:6], m[5, 2:6] = 100, 140  # anti-aliased edges: 140 is on, 100 is off
    cv2.imwrite(str(tmp_path / "soft.png"), m)
    got = read_mask(tmp_path / "soft.png")
    assert int(got.sum()) == 12 and got[0, 5, 3] == 1 and got[0, 2, 3] == 0


def test_palette_png_with_dark_colours_keeps_every_instance(tmp_path: Path) -> None:
    # OpenCV expands a palette to BGR colours; (64, 0, 0) is a quarter of full scale and used to
    # vanish under a 0.5 threshold. Each colour is one instance.
    path = palette_png(tmp_path / "pal.png", _blobs(), [(0, 0, 0), (64, 0, 0), (0, 64, 128)])
    labels = read_mask_labels(path)
    assert sorted(np.unique(labels.numpy()).tolist()) == [0, 1, 2]
    assert int((labels > 0).sum()) == 18
    assert len({int(labels[2, 2]), int(labels[8, 7])}) == 2  # the two blobs differ


def test_instance_id_image_splits_into_labels(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "ids.png"), _blobs())
    labels = read_mask_labels(tmp_path / "ids.png")
    assert int((labels == 1).sum()) == 9 and int((labels == 2).sum()) == 9
    ids16 = _blobs().astype(np.uint16) * 1000  # 16-bit panoptic-style ids
    cv2.imwrite(str(tmp_path / "ids16.png"), ids16)
    assert int(read_mask_labels(tmp_path / "ids16.png").max()) == 2


def test_rgba_mask_reads_its_alpha(tmp_path: Path) -> None:
    m = np.zeros((8, 8, 4), np.uint8)
    m[..., :3] = 200  # colour everywhere; the alpha says where the object is
    m[1:4, 1:4, 3] = 255
    cv2.imwrite(str(tmp_path / "rgba.png"), m)
    assert int(read_mask(tmp_path / "rgba.png").sum()) == 9


def test_unreadable_encodings_are_refused_with_the_values(tmp_path: Path) -> None:
    # 400 distinct values, all below half scale: too many for instance ids, too faint for soft
    cv2.imwrite(str(tmp_path / "noise.png"), np.arange(1, 401, dtype=np.uint16).reshape(20, 20))
    with pytest.raises(MaskError, match=r"noise\.png: cannot tell how to read this mask: 400 "):
        read_mask(tmp_path / "noise.png")
    photo = np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "photo.png"), photo)
    with pytest.raises(MaskError, match=r"photo\.png: colour mask with \d+ colours"):
        read_mask(tmp_path / "photo.png")
    with pytest.raises(MaskError, match="encoding must be one of"):
        read_mask(tmp_path / "photo.png", encoding="rle")  # type: ignore[arg-type]


def test_mask_names_allow_underscores_and_instance_numbers() -> None:
    ids = {"img_001", "12"}
    assert split_mask_name("img_001_person", ids) == ("img_001", "person")
    assert split_mask_name("img_001_person_3", ids) == ("img_001", "person")
    assert split_mask_name("00012_eye_g", ids) == ("12", "eye_g")
    assert split_mask_name("00012_eye_g_0", ids) == ("12", "eye_g")
    assert split_mask_name("img_002_person", ids) is None


def _folder(tmp_path: Path) -> tuple[Path, Path]:
    img, msk = tmp_path / "img", tmp_path / "mask"
    img.mkdir()
    msk.mkdir()
    rng = np.random.default_rng(0)
    for stem in ("scene_a", "scene_b", "scene_c"):
        cv2.imwrite(str(img / f"{stem}.png"), rng.integers(0, 255, (12, 12, 3), dtype=np.uint8))
    cv2.imwrite(str(msk / "scene_a_person.png"), _blobs())  # one file, two instances (ids)
    one = np.zeros((12, 12), np.uint8)
    one[4:9, 4:9] = 255
    cv2.imwrite(str(msk / "scene_b_person_1.png"), one)  # per-instance files
    cv2.imwrite(str(msk / "scene_b_person_2.png"), np.roll(one, 3, axis=1))
    return img, msk


def test_mask_folder_splits_instances_into_cutouts(tmp_path: Path) -> None:
    img, msk = _folder(tmp_path)
    src = MaskFolder(str(img), str(msk), min_area=1)
    index = src.scan(ClassSet(["person"]), BadSampleLog())
    assert [r.key for r in index.backgrounds] == ["scene_c.png"]
    assert sorted(r.key for r in index.naturals) == ["scene_a.png", "scene_b.png"]
    ids = sorted(o.object_id for o in index.objects)
    assert ids == [
        "scene_a_person.png#1",
        "scene_a_person.png#2",
        "scene_b_person_1.png",
        "scene_b_person_2.png",
    ]
    a = next(r for r in index.naturals if r.key == "scene_a.png")
    cuts = src.load_objects(a, [o for o in index.objects if o.image == a])
    assert [tuple(m.shape) for _, m in cuts] == [(1, 3, 3), (1, 3, 3)]  # not one 9x8 group
    _, cls_mask = src.load_natural(a)
    assert int(cls_mask.sum()) == 18
    b = next(r for r in index.naturals if r.key == "scene_b.png")
    assert int(src.load_natural(b)[1].sum()) == 25 + 25 - 10  # union of two overlapping files
    assert src.list_categories() == ["person"]


def _recipe(tmp_path: Path, img: Path, msk: Path, names: list[str], **extra: object) -> Path:
    """A blind-pairs recipe over the mask folder ``img`` / ``msk``."""
    import yaml

    path = tmp_path / "r.yaml"
    source = {
        "class_path": "mask-folder",
        "init_args": {"image_dir": str(img), "mask_dir": str(msk), **extra},
    }
    data = {
        "class_path": "blind-pairs",
        "init_args": {
            "sources": [source],
            "class_set": {"class_path": "classes", "init_args": {"names": names}},
            "image_size": 32,
        },
    }
    path.write_text(yaml.safe_dump({"blindkit_recipe": 1, "data": data}))
    return path


def test_recipe_validate_opens_a_sample_of_the_mask_folder(tmp_path: Path) -> None:
    img, msk = _folder(tmp_path)

    def recipe(**extra: object) -> Path:
        return _recipe(tmp_path, img, msk, ["person"], **extra)

    check_recipe([recipe()])
    cv2.imwrite(str(msk / "scene_c_person.png"), np.full((6, 6), 255, np.uint8))
    with pytest.raises(
        RecipeError, match=r"scene_c_person\.png: mask is 6x6 but its image is 12x12"
    ):
        check_recipe([recipe()])
    check_recipe([recipe(resize_masks=True)])
    faint = np.arange(1, 401, dtype=np.uint16).reshape(20, 20)
    cv2.imwrite(str(msk / "scene_c_person.png"), faint)
    with pytest.raises(RecipeError, match=r"scene_c_person\.png: cannot tell how to read"):
        check_recipe([recipe(resize_masks=True)])
    (msk / "scene_c_person.png").unlink()
    cv2.imwrite(str(msk / "nounderscore.png"), np.full((12, 12), 255, np.uint8))
    with pytest.raises(RecipeError, match=r"nounderscore\.png: mask name is not <id>_<class>"):
        check_recipe([recipe()])


def test_recipe_validate_names_a_misspelt_mask_class(tmp_path: Path) -> None:
    img, msk = _folder(tmp_path)
    with pytest.raises(RecipeError, match=r"'persn' is not a category of the sources; .*person"):
        check_recipe([_recipe(tmp_path, img, msk, ["persn"])])
