"""The car-removal reference of ``blindkit experiment carpark``: frames with the cars inpainted.

The reference row of every table is the non-blind encoder + head trained and tested on frames
whose every car was inpainted by OpenCV's Telea (radius 3) from the run's own true car masks
(``instances.json``). It is the localisation counterpart of the ``telea_vqvae`` reference of
the blindness harness: what mask-given car removal gives a frozen encoder, the bar a car-blind
encoder is measured against. Only the pixels inside the car masks change.

Example:
    >>> from blindkit.experiments.carpark_reference import car_masks, telea_frames
    >>> # frames = PoseFrames(root, "D1T1/centre"); clean = telea_frames(frames)
"""

from __future__ import annotations

import copy
import json

import torch
from pycocotools import mask as mask_utils
from torch import Tensor

from blindkit.downstream import PoseFrames
from blindkit.errors import BlindkitError
from blindkit.evaluation.baselines import OpenCVInpainter

__all__ = ["ReferenceError", "car_masks", "telea_frames"]


class ReferenceError(BlindkitError, ValueError):
    """A run's car masks cannot be read for the reference row."""


def car_masks(ds: PoseFrames) -> Tensor:
    """``(N, 1, H, W)``: the union of the car instances of each of ``ds``'s frames.

    Read from the run's ``instances.json`` (COCO, one RLE per car and frame).

    Raises:
        ReferenceError: the run has no readable ``instances.json``.
    """
    path = ds.folder / "instances.json"
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReferenceError(f"{path}: cannot read the car masks ({exc})".splitlines()[0]) from exc
    ids = {img["file_name"]: img["id"] for img in doc["images"]}
    h, w = ds[0]["image"].shape[-2:]
    out = torch.zeros(len(ds), 1, h, w)
    row = {ids[f"images/{f.name}"]: i for i, f in enumerate(ds.files)}
    for a in doc["annotations"]:
        i = row.get(a["image_id"])
        if i is not None:
            m = torch.from_numpy(mask_utils.decode(a["segmentation"]).astype("float32"))
            out[i, 0] = out[i, 0].maximum(m)
    return out


def telea_frames(ds: PoseFrames, masks: Tensor | None = None) -> PoseFrames:
    """A copy of ``ds`` whose frames have every car inpainted (Telea, radius 3).

    ``ds`` itself is left as it was; the copy holds its frames in memory.

    Args:
        ds: the frames as rendered.
        masks: ``car_masks(ds)``, computed here when not given.
    """
    images = torch.stack([ds[i]["image"] for i in range(len(ds))])
    masks = car_masks(ds) if masks is None else masks
    filled = torch.cat(
        [OpenCVInpainter()(x, m) for x, m in zip(images.split(64), masks.split(64), strict=True)]
    )
    out = copy.copy(ds)
    out.images = list(filled)
    out.sequence = f"{ds.sequence} (Telea)"
    return out
