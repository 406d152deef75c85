"""Helpers of the extending tests: the example plugins, and tiny data every recipe can use.

The three plugins of ``plugins/`` are loaded once, at collection, through a patched
entry-point list (the same ``importlib.metadata.EntryPoint`` objects their ``pyproject.toml``
declares), so the registry-wide tests are parametrised over built-ins *and* plugins. One test
(test_install.py) installs a plugin for real.

Tiny data is written by the tests themselves (seeded, a few KB): COCO JSON + PNGs with any
class names, CelebAMask-HQ-style mask folders, RGBA cut-outs, plain images, images with
coloured blobs, a three-run car-park render (32 px, one floor) and a tiny encoder checkpoint.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from importlib.metadata import EntryPoint
from pathlib import Path

import cv2
import numpy as np
import tomllib

import blindkit.registry as reg

REPO = Path(__file__).resolve().parents[2]
PLUGINS_DIR = REPO / "plugins"
PLUGINS = sorted(p for p in PLUGINS_DIR.iterdir() if (p / "pyproject.toml").is_file())
TINY_NET = {"channels": 16, "res_blocks": 1, "res_channels": 8, "embed_dim": 8, "num_codes": 16}
CARPARK_RUNS = ("D1T1", "D1T2", "D2T1")


def plugin_entry_points(plugin: Path) -> list[EntryPoint]:
    """The ``blindkit.plugins`` entry points a plugin's ``pyproject.toml`` declares."""
    meta = tomllib.loads((plugin / "pyproject.toml").read_text())
    declared = meta["project"]["entry-points"][reg.ENTRY_POINT_GROUP]
    return [EntryPoint(name, value, reg.ENTRY_POINT_GROUP) for name, value in declared.items()]


def load_example_plugins() -> list[reg.PluginLoad]:
    """Put each plugin's ``src`` on ``sys.path`` and load its declared entry points."""
    eps: list[EntryPoint] = []
    for plugin in PLUGINS:
        src = str(plugin / "src")
        if src not in sys.path:
            sys.path.insert(0, src)
        eps += plugin_entry_points(plugin)
    original = reg._iter_entry_points
    reg._iter_entry_points = lambda group: [*original(group), *eps]  # type: ignore[assignment]
    try:
        return reg.load_plugins(use_env=False, strict=True)
    finally:
        reg._iter_entry_points = original  # type: ignore[assignment]


PLUGIN_LOADS = load_example_plugins()


# ------------------------------------------------------------------ image generators
def smooth_image(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A smooth colour gradient, uint8 BGR."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    base = rng.uniform(40, 200, 3).astype(np.float32)
    gx, gy = rng.uniform(-1.5, 1.5, 3), rng.uniform(-1.5, 1.5, 3)
    return np.clip(base + gx * xx[..., None] + gy * yy[..., None], 0, 255).astype(np.uint8)


def write_images(root: Path, n: int = 8, h: int = 40, w: int = 48, seed: int = 0) -> Path:
    """``n`` plain backgrounds ``root/<i>.png``."""
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        cv2.imwrite(str(root / f"{i}.png"), smooth_image(rng, h, w))
    return root


def write_coco(
    root: Path, classes: Sequence[str], per_class: int = 3, empty: int = 8, seed: int = 0
) -> Path:
    """A COCO folder (``images/``, ``annotations.json``) with ``per_class`` images of each class
    (one filled rectangle each) and ``empty`` images without any object."""
    rng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True, exist_ok=True)
    h, w = 40, 48
    cats = [
        {"id": i + 1, "name": c, "supercategory": "thing"}
        for i, c in enumerate(dict.fromkeys(classes))
    ]
    images, anns = [], []
    plan = [c["id"] for c in cats for _ in range(per_class)] + [0] * empty
    for iid, cid in enumerate(plan, start=1):
        img = smooth_image(rng, h, w)
        fname = f"{iid:06d}.png"
        if cid:
            x0, y0 = int(rng.integers(2, 16)), int(rng.integers(2, 12))
            x1, y1 = x0 + int(rng.integers(18, 28)), y0 + int(rng.integers(16, 24))
            cv2.rectangle(
                img, (x0, y0), (x1 - 1, y1 - 1), tuple(int(v) for v in rng.integers(0, 255, 3)), -1
            )
            poly = [x0, y0, x1, y0, x1, y1, x0, y1]
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": iid,
                    "category_id": cid,
                    "iscrowd": 0,
                    "segmentation": [[float(v) for v in poly]],
                    "area": float((x1 - x0) * (y1 - y0)),
                    "bbox": [x0, y0, x1 - x0, y1 - y0],
                }
            )
        cv2.imwrite(str(root / "images" / fname), img)
        images.append({"id": iid, "file_name": fname, "height": h, "width": w})
    (root / "annotations.json").write_text(
        json.dumps({"images": images, "annotations": anns, "categories": cats})
    )
    return root


def write_mask_folder(root: Path, classes: Sequence[str], n: int = 10, seed: int = 0) -> Path:
    """CelebAMask-HQ layout: ``img/<i>.png`` and ``mask/<i:05d>_<class>.png``; image ``i`` has a
    mask of ``classes[i % k]`` when ``i % 2 == 0``, none otherwise."""
    rng = np.random.default_rng(seed)
    (root / "img").mkdir(parents=True, exist_ok=True)
    (root / "mask").mkdir(parents=True, exist_ok=True)
    for i in range(n):
        cv2.imwrite(str(root / "img" / f"{i}.png"), smooth_image(rng, 32, 32))
        if i % 2 == 0:
            m = np.zeros((32, 32), np.uint8)
            m[6 + i % 4 : 22, 4:28] = 255
            cv2.imwrite(str(root / "mask" / f"{i:05d}_{classes[(i // 2) % len(classes)]}.png"), m)
    return root


def write_cutouts(root: Path, classes: Sequence[str], n: int = 3) -> Path:
    """RGBA cut-outs ``root/<class>/<i>.png``."""
    for k, cls in enumerate(classes):
        (root / cls).mkdir(parents=True, exist_ok=True)
        for i in range(n):
            img = np.zeros((20, 30, 4), np.uint8)
            img[..., :3] = (40 * k % 255, 200, 60 * i % 255)
            img[4:16, 3 + i : 27, 3] = 255
            cv2.imwrite(str(root / cls / f"{i}.png"), img)
    return root


def write_blob_photos(root: Path, rgb: Sequence[float], n: int = 8, seed: int = 0) -> Path:
    """Images ``root/<i>.png``; the even ones hold a disc of colour ``rgb`` (in [0, 1])."""
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    bgr = tuple(round(255 * v) for v in reversed(list(rgb)))
    for i in range(n):
        img = (smooth_image(rng, 40, 48) // 3).astype(np.uint8)  # dark: never in a bright range
        if i % 2 == 0:
            cv2.circle(img, (14 + i, 18), 9, bgr, -1)
        cv2.imwrite(str(root / f"{i}.png"), img)
    return root
