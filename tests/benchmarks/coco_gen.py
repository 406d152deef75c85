"""A COCO-sized instance file for the data-pipeline benchmark (generated, cached, seeded).

COCO train2017's shape: 118k images, 860k instances (about 7.3 per image, ~54 % of images show
a person, ~30 % of instances are persons, ~1 % are crowd regions in uncompressed RLE), polygons
of ~24 vertices (48 coordinates) on average, 1.13 polygons per instance. Image files are a small
pool of real files (COCO128 when present, else generated JPEGs) reused through symlinks, and
each image's annotated size is its pool file's size, so every read is a real decode.

Usage (normally through ``datamodule.py``):
    python tests/benchmarks/coco_gen.py --out /tmp/blindkit_bench_coco [--images 118287]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import cv2
import numpy as np

COCO_NAMES = [
    "person",
    "bicycle",
    "car",
    "motorcycle",
    "airplane",
    "bus",
    "train",
    "truck",
    "boat",
    "traffic_light",
    "fire_hydrant",
    "stop_sign",
    "parking_meter",
    "bench",
    "bird",
    "cat",
    "dog",
    "horse",
    "sheep",
    "cow",
    "elephant",
    "bear",
    "zebra",
    "giraffe",
    "backpack",
    "umbrella",
    "handbag",
    "tie",
    "suitcase",
    "frisbee",
    "skis",
    "snowboard",
    "sports_ball",
    "kite",
    "baseball_bat",
    "baseball_glove",
    "skateboard",
    "surfboard",
    "tennis_racket",
    "bottle",
    "wine_glass",
    "cup",
    "fork",
    "knife",
    "spoon",
    "bowl",
    "banana",
    "apple",
    "sandwich",
    "orange",
    "broccoli",
    "carrot",
    "hot_dog",
    "pizza",
    "donut",
    "cake",
    "chair",
    "couch",
    "potted_plant",
    "bed",
    "dining_table",
    "toilet",
    "tv",
    "laptop",
    "mouse",
    "remote",
    "keyboard",
    "cell_phone",
    "microwave",
    "oven",
    "toaster",
    "sink",
    "refrigerator",
    "book",
    "clock",
    "vase",
    "scissors",
    "teddy_bear",
    "hair_drier",
    "toothbrush",
]

REAL_POOL = Path(__file__).resolve().parents[3] / "shared" / "data" / "coco128" / "train2017"


def _pool(root: Path, n_generated: int = 16) -> list[tuple[str, int, int]]:
    """``(file, height, width)`` of the pool images (real COCO128 files, else generated)."""
    files = sorted(REAL_POOL.glob("*.jpg")) if REAL_POOL.is_dir() else []
    if not files:
        rng = np.random.default_rng(0)
        (root / "pool").mkdir(parents=True, exist_ok=True)
        for i in range(n_generated):
            img = cv2.GaussianBlur(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8), (0, 0), 3)
            cv2.imwrite(str(root / "pool" / f"{i}.jpg"), img)
        files = sorted((root / "pool").glob("*.jpg"))
    out = []
    for f in files:
        im = cv2.imread(str(f))
        if im is not None:
            out.append((str(f), int(im.shape[0]), int(im.shape[1])))
    return out


def _polygon(rng: np.random.Generator, h: int, w: int) -> list[float]:
    n = int(np.clip(rng.gamma(3.0, 8.0), 3, 200))
    cx, cy = rng.uniform(0, w), rng.uniform(0, h)
    r = float(np.exp(rng.uniform(np.log(3), np.log(min(h, w) / 2))))
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    rad = r * rng.uniform(0.5, 1.0, n)
    xs = np.clip(cx + rad * np.cos(ang), 0, w - 1)
    ys = np.clip(cy + rad * np.sin(ang), 0, h - 1)
    return np.round(np.stack([xs, ys], 1).reshape(-1), 2).tolist()


def _crowd_rle(rng: np.random.Generator, h: int, w: int) -> dict[str, object]:
    m = np.zeros((h, w), np.uint8)
    y0, x0 = int(rng.integers(0, h // 2)), int(rng.integers(0, w // 2))
    m[y0 : y0 + int(rng.integers(8, h // 2)), x0 : x0 + int(rng.integers(8, w // 2))] = 1
    flat = m.flatten(order="F")
    edges = np.flatnonzero(np.diff(flat)) + 1
    bounds = np.concatenate([[0], edges, [flat.size]])
    counts = np.diff(bounds).tolist()
    if flat[0] == 1:
        counts = [0, *counts]
    return {"size": [h, w], "counts": counts}


def generate(out: Path, n_images: int = 118_287, seed: int = 0) -> Path:
    """Write ``out/annotations.json`` and ``out/images/`` (symlinks); returns the JSON's path.

    The folder is reused when it already holds a complete file for the same arguments.
    """
    ann_path, stamp = out / "annotations.json", out / f".done-{n_images}-{seed}"
    if stamp.is_file() and ann_path.is_file():
        return ann_path
    rng = np.random.default_rng(seed)
    (out / "images").mkdir(parents=True, exist_ok=True)
    pool = _pool(out)
    cats = [{"id": i + 1, "name": n.replace("_", " ")} for i, n in enumerate(COCO_NAMES)]
    aid = 1
    with open(ann_path, "w") as f:
        f.write('{"categories": ' + json.dumps(cats) + ', "images": [')
        sizes = []
        for i in range(n_images):
            src, h, w = pool[i % len(pool)]
            name = f"{i + 1:012d}.jpg"
            link = out / "images" / name
            if not link.is_symlink():
                os.symlink(src, link)
            sizes.append((h, w))
            f.write(
                ("," if i else "")
                + json.dumps(
                    {"id": i + 1, "file_name": name, "height": h, "width": w, "license": 1}
                )
            )
        f.write('], "annotations": [')
        first = True
        for i, (h, w) in enumerate(sizes):
            n = 0 if rng.random() < 0.009 else int(rng.poisson(4.05)) + 1
            persons = int(rng.geometric(0.24)) if rng.random() < 0.54 else 0
            for k in range(n + persons):
                cid = 1 if k < persons else int(rng.integers(2, 81))
                crowd = rng.random() < 0.01
                if crowd:
                    seg: object = _crowd_rle(rng, h, w)
                else:
                    seg = [_polygon(rng, h, w) for _ in range(1 + int(rng.random() < 0.065) * 2)]
                ann = {
                    "segmentation": seg,
                    "area": 0.0,
                    "iscrowd": int(crowd),
                    "image_id": i + 1,
                    "bbox": [0.0, 0.0, 1.0, 1.0],
                    "category_id": cid,
                    "id": aid,
                }
                f.write(("" if first else ",") + json.dumps(ann, separators=(",", ":")))
                first, aid = False, aid + 1
        f.write("]}")
    stamp.write_text(str(aid - 1))
    return ann_path


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("/tmp/blindkit_bench_coco"))
    p.add_argument("--images", type=int, default=118_287)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    path = generate(a.out, a.images, a.seed)
    print(
        path,
        path.stat().st_size // 2**20,
        "MiB,",
        (a.out / f".done-{a.images}-{a.seed}").read_text(),
        "instances",
    )
