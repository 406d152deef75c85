"""Real-data tier: ``../shared/data/coco128`` (128 COCO train2017 images), skipped when absent."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from blindkit.batch import validate_blind_batch
from blindkit.data import (
    BadSampleLog,
    BlindDataModule,
    CocoInstances,
    HeldOutSplit,
    Overlay,
    OverlaySet,
)
from blindkit.data.class_sets import Car, Person
from blindkit.data.overlay_set_make import make_overlay_set

pytestmark = pytest.mark.realdata

ANN = "annotations/instances_train2017.json"


def _expected(root: Path, name: str) -> tuple[set[int], set[int], set[int]]:
    """Z_c, Z_c' and the non-crowd instance ids, straight from the raw JSON."""
    data = json.loads((root / ANN).read_text())
    cat = {c["name"]: c["id"] for c in data["categories"]}[name]
    with_class = {a["image_id"] for a in data["annotations"] if a["category_id"] == cat}
    all_ids = {im["id"] for im in data["images"]}
    instances = {
        a["id"] for a in data["annotations"] if a["category_id"] == cat and not a["iscrowd"]
    }
    return all_ids - with_class, with_class, instances


@pytest.mark.parametrize(("cls", "name"), [(Person, "person"), (Car, "car")])
def test_split_counts_match_the_json(coco128_root: Path, cls, name: str) -> None:
    z_c, z_cp, instances = _expected(coco128_root, name)
    src = CocoInstances(
        str(coco128_root / ANN), str(coco128_root / "train2017"), min_area=0, min_visibility=0
    )
    idx = src.scan(cls(), BadSampleLog())
    assert {int(r.image_id) for r in idx.backgrounds} == z_c
    assert {int(r.image_id) for r in idx.naturals} == z_cp
    assert {int(o.object_id) for o in idx.objects} == instances  # every non-crowd one, no crowd
    if name == "person":
        assert len(z_cp) == 61 and len(instances) <= 259  # README: 259 persons in 61 images
    else:
        assert len(z_cp) == 12
    filtered = CocoInstances(str(coco128_root / ANN), str(coco128_root / "train2017")).scan(
        cls(), BadSampleLog()
    )
    assert 0 < len(filtered.objects) < len(instances)
    assert all((o.area or 0) >= 256 for o in filtered.objects)


@pytest.mark.parametrize("cls", [Person, Car])
def test_pipeline_masks_cover_pasted_pixels(coco128_root: Path, cls) -> None:
    dm = BlindDataModule(
        [CocoInstances(str(coco128_root / ANN), str(coco128_root / "train2017"))],
        cls(),
        overlay=Overlay(k_min=1, k_max=2, seed=0),
        image_size=64,
        batch_size=8,
        natural_ratio=0.5,
        augment=True,
    )
    dm.setup("fit")
    batch = dm.on_after_batch_transfer(next(iter(dm.train_dataloader())), 0)
    validate_blind_batch(batch)
    m = batch["overlay_mask"]
    changed = (batch["overlay"] - batch["image"]).abs().amax(1, keepdim=True) > 0
    assert m.sum() > 0 and not (changed & (m == 0)).any()
    assert batch["natural"].shape == (4, 3, 64, 64) and batch["natural_mask"].sum() > 0


def test_overlay_set_from_coco128(coco128_root: Path, tmp_path: Path) -> None:
    dm = BlindDataModule(
        [CocoInstances(str(coco128_root / ANN), str(coco128_root / "train2017"))],
        Person(),
        image_size=64,
        held_out=HeldOutSplit(0.2, seed=0),
    )
    root = make_overlay_set(dm, tmp_path / "person_set", n=6, seed=0)  # tmp, never the repo
    ds = OverlaySet(root, class_name="person")
    assert len(ds) == 6
    split = HeldOutSplit(0.2, seed=0)
    for i in range(6):
        rec = ds.record(i)
        assert split(rec["image"]) and split(rec["objects"][0]["image"])
        item = ds[i]
        changed = (item["overlay"] - item["image"]).abs().amax(0) > 1.5 / 255
        assert (
            item["overlay_mask"].sum() > 0 and not (changed & (item["overlay_mask"][0] == 0)).any()
        )
        assert torch.all(item["overlay_mask"].unique() <= 1)
