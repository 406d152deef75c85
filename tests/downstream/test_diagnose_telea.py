"""``tools/diagnose_localisation.py --telea``: the car masks and the inpainted frames."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from pycocotools import mask as mask_utils

from blindkit.cli import main as cli
from blindkit.downstream import PoseFrames

_TOOLS = Path(__file__).resolve().parents[2] / "tools"


@pytest.fixture(scope="module")
def tool():
    sys.path.insert(0, str(_TOOLS))  # the tool imports nothing from tools/: only itself
    try:
        yield importlib.import_module("diagnose_localisation")
    finally:
        sys.path.remove(str(_TOOLS))
        sys.modules.pop("diagnose_localisation", None)


@pytest.fixture(scope="module")
def frames(tmp_path_factory) -> PoseFrames:
    out = tmp_path_factory.mktemp("carpark")
    opts = "--size 32 --floors 2 --runs D1T1 --cameras centre --spacing 4 --pretrain 0 --quiet"
    assert cli(["data", "carpark", "--out", str(out), *opts.split()]) == 0
    return PoseFrames(out, "D1T1/centre")


def test_car_masks_are_the_union_of_each_frames_instances(tool, frames) -> None:
    masks = tool.car_masks(frames)
    doc = json.loads((frames.folder / "instances.json").read_text())
    ids = {im["file_name"]: im["id"] for im in doc["images"]}
    assert masks.shape == (len(frames), 1, 32, 32) and masks.sum() > 0
    for i, f in enumerate(frames.files):
        want = np.zeros((32, 32), bool)
        for a in doc["annotations"]:
            if a["image_id"] == ids[f"images/{f.name}"]:
                want |= mask_utils.decode(a["segmentation"]).astype(bool)
        assert np.array_equal(masks[i, 0].numpy().astype(bool), want), f.name


def test_telea_frames_change_only_the_cars(tool, frames) -> None:
    masks = tool.car_masks(frames)
    out = tool.telea_frames(frames, masks)
    x = torch.stack([frames[i]["image"] for i in range(len(frames))])
    y = torch.stack([out[i]["image"] for i in range(len(out))])
    d = (x - y).abs().amax(1, keepdim=True)
    assert torch.equal(d * (1 - masks), torch.zeros_like(d))  # 8-bit PNGs round-trip exactly
    assert (d * masks).sum() / masks.sum() > 0.02  # the cars are painted over
    assert frames.images is not None and torch.equal(frames[0]["image"], x[0])  # input kept
    assert out.sequence.endswith("(Telea)") and len(out) == len(frames)
