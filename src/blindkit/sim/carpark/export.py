"""File formats of the simulator's output: poses CSV, COCO instances, PNG frames, previews.

* ``poses.csv``: header ``frame,floor,x,y,z,qw,qx,qy,qz``; one row per frame; metres in the
  world (map) frame; ``q`` the unit quaternion (``w >= 0``) of the camera body (x forward,
  y left, z up) to world rotation.
* ``instances.json``: COCO instances, category ``car`` (id 1), compressed-RLE segmentations
  written by ``pycocotools.mask.encode`` (never hand-written), ``iscrowd: 0``; each
  annotation also carries ``track_id``, the car's identity (stable across the frames of a run
  and across the runs of a day that share the car).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from pycocotools import mask as mask_utils
from torch import Tensor

from blindkit.images import write_png, write_uint8

__all__ = [
    "POSE_HEADER",
    "CocoWriter",
    "instance_colours",
    "preview_grid",
    "write_poses_csv",
    "write_rgb",
]

POSE_HEADER = ("frame", "floor", "x", "y", "z", "qw", "qx", "qy", "qz")
CAR_CATEGORY = {"id": 1, "name": "car", "supercategory": "vehicle"}


def write_rgb(path: Path, rgb: Tensor) -> Path:
    """Write a ``(3, H, W)`` float frame in ``[0, 1]`` as an 8-bit PNG (:func:`write_png`)."""
    return write_png(path, rgb)


def write_poses_csv(
    path: Path, frames: Sequence[int], floors: Tensor, position: Tensor, quat: Tensor
) -> None:
    """Write ``poses.csv`` (see the module docstring)."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(POSE_HEADER)
        for i, f in enumerate(frames):
            p, q = position[i].tolist(), quat[i].tolist()
            w.writerow([f, int(floors[i]), *(f"{v:.5f}" for v in p), *(f"{v:.7f}" for v in q)])


class CocoWriter:
    """Collect COCO image and annotation entries of car instances, then write them.

    Args:
        min_area: instances smaller than this many pixels are not annotated.
    """

    def __init__(self, min_area: int = 4) -> None:
        self.images: list[dict[str, Any]] = []
        self.annotations: list[dict[str, Any]] = []
        self.min_area = min_area

    def add_image(self, image_id: int, file_name: str, height: int, width: int) -> None:
        """Add an image entry without annotations (a car-free background)."""
        self.images.append(
            {"id": image_id, "file_name": file_name, "height": height, "width": width}
        )

    def add(self, image_id: int, file_name: str, instance: Tensor, track: dict[int, int]) -> None:
        """Add one image and the cars of its ``(H, W)`` instance-id map."""
        h, w = instance.shape
        self.add_image(image_id, file_name, h, w)
        ids = torch.unique(instance)
        ids = ids[ids > 0]
        if len(ids) == 0:
            return
        masks = (instance[None] == ids[:, None, None]).permute(1, 2, 0).cpu().numpy()
        rles = mask_utils.encode(np.asfortranarray(masks.astype(np.uint8)))
        areas = mask_utils.area(rles)
        boxes = mask_utils.toBbox(rles)
        for k, rle in enumerate(rles):
            if int(areas[k]) < self.min_area:
                continue
            self.annotations.append(
                {
                    "id": len(self.annotations) + 1,
                    "image_id": image_id,
                    "category_id": 1,
                    "segmentation": {"size": [h, w], "counts": rle["counts"].decode("ascii")},
                    "area": int(areas[k]),
                    "bbox": [float(v) for v in boxes[k]],
                    "iscrowd": 0,
                    "track_id": int(track.get(int(ids[k]), int(ids[k]))),
                }
            )

    def write(self, path: Path, description: str) -> None:
        """Write ``instances.json``."""
        doc = {
            "info": {"description": description, "version": "1.0"},
            "licenses": [],
            "images": self.images,
            "annotations": self.annotations,
            "categories": [CAR_CATEGORY],
        }
        path.write_text(json.dumps(doc))


def instance_colours(instance: Tensor) -> Tensor:
    """``(3, H, W)`` false colours of an ``(H, W)`` instance map (black background)."""
    i = instance.float()
    col = torch.stack([torch.sin(i * 1.3), torch.sin(i * 2.1), torch.sin(i * 0.7)]).abs()
    return col * 0.8 * (instance > 0).float() + 0.2 * (instance > 0).float()


def preview_grid(rows: Sequence[tuple[str, Tensor, Tensor]], path: Path, pad: int = 4) -> Path:
    """Write a preview PNG: per row a label, frames on top, below them tinted by their car masks.

    Args:
        rows: ``(label, rgb (N, 3, H, W), instance (N, H, W))`` per row.
        path: the PNG to write.
        pad: pixels between tiles.
    """
    tiles: list[np.ndarray] = []
    for label, rgb, inst in rows:
        n, _, h, w = rgb.shape
        tint = rgb * 0.45 + instance_colours_batch(inst) * 0.55 * (inst > 0)[:, None].float()
        tint = tint + rgb * 0.55 * (inst == 0)[:, None].float()
        strip = torch.ones(3, 2 * h + pad, n * (w + pad) - pad)
        for i in range(n):
            x = i * (w + pad)
            strip[:, :h, x : x + w] = rgb[i]
            strip[:, h + pad :, x : x + w] = tint[i]
        arr = (strip.clamp(0, 1) * 255).byte().permute(1, 2, 0).numpy().copy()
        head = np.full((22, arr.shape[1], 3), 255, np.uint8)
        cv2.putText(head, label, (2, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(np.concatenate([head, arr, np.full((pad, arr.shape[1], 3), 255, np.uint8)]))
    width = max(t.shape[1] for t in tiles)
    tiles = [
        np.pad(t, ((0, 0), (0, width - t.shape[1]), (0, 0)), constant_values=255) for t in tiles
    ]
    return write_uint8(path, cv2.cvtColor(np.concatenate(tiles), cv2.COLOR_RGB2BGR))


def instance_colours_batch(instance: Tensor) -> Tensor:
    """:func:`instance_colours` of ``(N, H, W)`` maps: ``(N, 3, H, W)``."""
    return torch.stack([instance_colours(m) for m in instance])
