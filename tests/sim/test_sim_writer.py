"""``blindkit data carpark`` output: frames, poses, COCO instances, pretraining pairs."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch
from pycocotools import mask as mask_utils

from blindkit.cli import main as cli
from blindkit.data.class_sets import Car
from blindkit.data.coco import CocoInstances
from blindkit.data.io import read_image
from blindkit.data.overlay_set import OverlaySet
from blindkit.data.source import BadSampleLog
from blindkit.sim.carpark import (
    DEFAULT_RIG,
    CarparkRenderer,
    TrajectoryConfig,
    camera_batch,
    drive,
    run_scene,
)
from blindkit.sim.carpark.cars import derive_seed
from blindkit.sim.carpark.writer import CarparkData


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("carpark")
    argv = [
        "data",
        "carpark",
        "--out",
        str(out),
        "--size",
        "32",
        "--floors",
        "2",
        "--runs",
        "D1T1",
        "--cameras",
        "centre",
        "--spacing",
        "4",
        "--pretrain",
        "6",
        "--pretrain-days",
        "2",
        "--preview",
        "--quiet",
        "--threads",
        "1",
    ]
    assert cli(argv) == 0
    return out


def test_frames_and_poses(written):
    seq = written / "D1T1" / "centre"
    rows = list(csv.reader((seq / "poses.csv").open()))
    assert rows[0] == ["frame", "floor", "x", "y", "z", "qw", "qx", "qy", "qz"]
    assert len(rows) > 20
    for r in rows[1:]:
        q = np.array([float(v) for v in r[5:]])
        assert abs(np.linalg.norm(q) - 1) < 1e-5 and q[0] >= 0
        assert (seq / "images" / f"{int(r[0]):06d}.png").is_file()
    floors = {int(r[1]) for r in rows[1:]}
    assert floors == {0, 1}
    manifest = json.loads((written / "carpark.json").read_text())
    assert manifest["runs"]["D1T1"]["cameras"]["centre"]["frames"] == len(rows) - 1
    assert (written / "preview.png").is_file()


def test_coco_masks_are_the_rendered_instances(written):
    """Decoding the COCO RLEs gives back the renderer's instance masks, frame for frame."""
    doc = json.loads((written / "D1T1" / "centre" / "instances.json").read_text())
    assert doc["categories"] == [{"id": 1, "name": "car", "supercategory": "vehicle"}]
    data = CarparkData(size=32, floors=2, spacing=4)
    scene = run_scene(data.layout, "D1T1")
    traj = drive(data.layout, TrajectoryConfig(spacing=4), derive_seed(0, "drive", "D1T1"))
    views = camera_batch(DEFAULT_RIG[2], traj.rotation, traj.position, traj.level, 32)
    img = max(
        doc["images"], key=lambda im: sum(a["image_id"] == im["id"] for a in doc["annotations"])
    )
    res = CarparkRenderer(scene).render(views.subset(torch.tensor([img["id"]])))
    anns = [a for a in doc["annotations"] if a["image_id"] == img["id"]]
    assert anns
    for a in anns:
        m = mask_utils.decode(
            {"size": a["segmentation"]["size"], "counts": a["segmentation"]["counts"].encode()}
        )
        inst = next(k for k, v in scene.car_uid.items() if v == a["track_id"])
        assert np.array_equal(m.astype(bool), (res.instance[0] == inst).numpy())
        assert a["area"] == int(m.sum())


def test_pretrain_pairs_and_coco_source(written):
    pairs = OverlaySet(written / "pretrain")
    assert len(pairs) == 6 and pairs.classes == ["car"]
    item = pairs[0]
    outside = item["overlay_mask"].expand_as(item["image"]) == 0
    # x_c and x_c' differ only where the cars are (8-bit rounding aside).
    assert float((item["image"] - item["overlay"]).abs()[outside].max()) <= 1 / 255 + 1e-6
    src = CocoInstances(
        str(written / "pretrain" / "instances.json"),
        str(written / "pretrain"),
        min_area=4,
        min_visibility=0.0,
    )
    index = src.scan(Car(), BadSampleLog("raise"))
    keys = {ref.key for ref in index.backgrounds}
    assert {f"clean/{i:06d}.png" for i in range(6)} <= keys  # the car-free views are Z_c
    assert len(index.naturals) >= 1 and len(index.objects) >= 1
    x = read_image(written / "pretrain" / "overlay" / "000000.png")
    assert x.shape == (3, 32, 32)


def test_bad_input_is_reported(tmp_path, capsys):
    assert cli(["data", "carpark", "--out", str(tmp_path), "--runs", "D1X1"]) == 2
    assert "D<day>T<trial>" in capsys.readouterr().err
    assert (
        cli(["data", "carpark", "--out", str(tmp_path), "--cameras", "roof", "--floors", "1"]) == 2
    )
    assert "unknown camera 'roof'" in capsys.readouterr().err
