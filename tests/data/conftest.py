"""Tiny generated datasets for the data tests: a COCO folder, a mask folder, cut-outs, images.

Everything is written into ``tmp_path`` by the tests themselves, seeded, a few KB each.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from pycocotools import mask as mask_utils

H, W = 48, 64
CATEGORIES = [
    {"id": 1, "name": "person", "supercategory": "person"},
    {"id": 3, "name": "car", "supercategory": "vehicle"},
    {"id": 8, "name": "truck", "supercategory": "vehicle"},
    {"id": 18, "name": "dog", "supercategory": "animal"},
]


def smooth_image(rng: np.random.Generator, h: int = H, w: int = W) -> np.ndarray:
    """A smooth colour gradient (uint8 BGR)."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    base = rng.uniform(40, 200, 3).astype(np.float32)
    gx, gy = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
    img = base + gx * xx[..., None] + gy * yy[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def rect_poly(x0: float, y0: float, x1: float, y1: float) -> list[float]:
    return [x0, y0, x1, y0, x1, y1, x0, y1]


def coco_layout() -> dict[str, Any]:
    """The annotation plan of the fake COCO set (image id -> annotations).

    1: a car (20x16) and a person; 2: only a dog; 3: nothing; 4: a crowd car (RLE) only;
    5: a truck and a tiny car (4x4); 6: a car half covered by a person; 7: a dog.
    """
    return {
        1: [("car", rect_poly(4, 4, 24, 20), 0), ("person", rect_poly(40, 10, 52, 40), 0)],
        2: [("dog", rect_poly(10, 10, 30, 30), 0)],
        3: [],
        4: [("car", "crowd", 1)],
        5: [("truck", rect_poly(5, 5, 45, 40), 0), ("car", rect_poly(50, 30, 54, 34), 0)],
        6: [("car", rect_poly(10, 10, 30, 30), 0), ("person", rect_poly(10, 10, 30, 26), 0)],
        7: [("dog", [[20, 5, 40, 5, 30, 30]], 0)],
    }


def write_coco(
    root: Path, seed: int = 0, layout: dict[int, list[Any]] | None = None
) -> dict[str, Any]:
    """Write images/ and annotations.json; returns the JSON dict."""
    rng = np.random.default_rng(seed)
    img_dir = root / "images"
    img_dir.mkdir(parents=True, exist_ok=True)
    cat_id = {c["name"]: c["id"] for c in CATEGORIES}
    images, anns = [], []
    aid = 100
    for iid, objs in (layout or coco_layout()).items():
        fname = f"{iid:012d}.png"
        img = smooth_image(rng)
        for name, seg, _crowd in objs:
            if seg == "crowd":
                continue
            polys = seg if isinstance(seg[0], list) else [seg]
            for poly in polys:
                pts = np.array(poly, np.float32).reshape(-1, 2).round().astype(np.int32)
                colour = (
                    (0, 0, 255)
                    if name == "car"
                    else (255, 0, 0)
                    if name == "person"
                    else (0, 255, 0)
                )
                cv2.fillPoly(img, [pts], colour)
        cv2.imwrite(str(img_dir / fname), img)
        images.append({"id": iid, "file_name": fname, "height": H, "width": W})
        for name, seg, crowd in objs:
            if seg == "crowd":
                m = np.zeros((H, W), np.uint8, order="F")
                m[20:40, 5:60] = 1
                rle = mask_utils.encode(np.asfortranarray(m))
                segmentation: Any = {"size": [H, W], "counts": rle["counts"].decode("ascii")}
            else:
                segmentation = seg if isinstance(seg[0], list) else [seg]
            anns.append(
                {
                    "id": aid,
                    "image_id": iid,
                    "category_id": cat_id[name],
                    "iscrowd": crowd,
                    "segmentation": segmentation,
                    "area": 0.0,
                    "bbox": [0, 0, 1, 1],
                }
            )
            aid += 1
    data = {"images": images, "annotations": anns, "categories": CATEGORIES}
    (root / "annotations.json").write_text(json.dumps(data))
    return data


@pytest.fixture
def coco_dir(tmp_path: Path) -> Path:
    """A fake COCO folder: ``images/`` and ``annotations.json`` (see :func:`coco_layout`)."""
    write_coco(tmp_path / "coco")
    return tmp_path / "coco"


@pytest.fixture
def make_coco(tmp_path: Path) -> Callable[..., Path]:
    """Factory of fake COCO folders with a custom layout."""

    def make(name: str = "c", layout: dict[int, list[Any]] | None = None, seed: int = 0) -> Path:
        write_coco(tmp_path / name, seed, layout)
        return tmp_path / name

    return make


@pytest.fixture
def mask_dir(tmp_path: Path) -> Path:
    """CelebAMask-HQ layout: ``img/<id>.jpg``; ``mask/<k>/<id:05d>_<class>.png``.

    Images 0-5; glasses (``eye_g``) on 0, 2, 4 (masks in sub-folders), ``hat`` on 1, ``skin``
    everywhere.
    """
    rng = np.random.default_rng(1)
    root = tmp_path / "celeb"
    (root / "img").mkdir(parents=True)
    for i in range(6):
        cv2.imwrite(str(root / "img" / f"{i}.jpg"), smooth_image(rng, 32, 32))
        sub = root / "mask" / str(i // 3)
        sub.mkdir(parents=True, exist_ok=True)
        skin = np.zeros((32, 32), np.uint8)
        skin[4:28, 6:26] = 255
        cv2.imwrite(str(sub / f"{i:05d}_skin.png"), skin)
        if i % 2 == 0:
            g = np.zeros((32, 32), np.uint8)
            g[10:16, 6:26] = 255
            cv2.imwrite(str(sub / f"{i:05d}_eye_g.png"), g)
        if i == 1:
            hat = np.zeros((32, 32), np.uint8)
            hat[0:8, 4:28] = 255
            cv2.imwrite(str(sub / f"{i:05d}_hat.png"), hat)
    return root


@pytest.fixture
def cutout_dir(tmp_path: Path) -> Path:
    """RGBA cut-outs: ``cutouts/car/*.png`` (3) and ``cutouts/person/*.png`` (2)."""
    root = tmp_path / "cutouts"
    for cls, n, colour in (("car", 3, (0, 0, 255)), ("person", 2, (255, 0, 0))):
        (root / cls).mkdir(parents=True)
        for i in range(n):
            img = np.zeros((20, 30, 4), np.uint8)
            img[..., :3] = colour
            img[4:16, 3 + i : 27, 3] = 255
            cv2.imwrite(str(root / cls / f"{i}.png"), img)
    return root


@pytest.fixture
def image_dir(tmp_path: Path) -> Path:
    """Plain backgrounds: ``backgrounds/*.png`` (6, 40x56) in two sub-folders."""
    rng = np.random.default_rng(2)
    root = tmp_path / "backgrounds"
    for i in range(6):
        sub = root / f"s{i % 2}"
        sub.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(sub / f"{i}.png"), smooth_image(rng, 40, 56))
    return root
