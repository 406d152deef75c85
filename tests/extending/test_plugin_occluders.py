"""The procedural-occluders plugin: deterministic textured polygons, pasted by BlindDataModule."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from blindkit_occluders import Occluders, ProceduralOccluders, occluder
from extending_helpers import write_images

from blindkit.batch import validate_blind_batch
from blindkit.data import (
    BadSampleLog,
    BlindDataModule,
    ClassSet,
    ClassSetError,
    ImageFolder,
    Source,
)
from blindkit.registry import REGISTRY


def test_registered_with_the_source_interface() -> None:
    entry = {e.name: e for e in REGISTRY.list("overlay_source")}["procedural-occluders"]
    assert entry.obj is ProceduralOccluders and issubclass(entry.obj, Source)
    assert entry.origin.startswith("plugin:occluders")
    assert REGISTRY.get("class_set", "occluders") is Occluders


def test_occluders_are_deterministic_varied_polygons() -> None:
    a_rgb, a_mask = occluder(3, size=32, seed=7)
    b_rgb, b_mask = occluder(3, size=32, seed=7)
    assert torch.equal(a_rgb, b_rgb) and torch.equal(a_mask, b_mask)
    assert a_rgb.shape == (3, 32, 32) and a_mask.shape == (1, 32, 32)
    masks = torch.stack([occluder(i, size=32, seed=7)[1] for i in range(16)])
    areas = masks.sum((1, 2, 3))
    assert bool((areas > 32).all()) and bool((areas < 32 * 32).all())  # a polygon, not the canvas
    assert len({round(float(a)) for a in areas}) > 8  # shapes differ

    def spread(texture: str, i: int) -> float:
        rgb, mask = occluder(i, size=32, textures=[texture], seed=1)
        return float(rgb[:, mask[0] > 0].std(1).max())

    assert max(spread("flat", i) for i in range(8)) < 1e-5  # one colour per occluder
    assert sum(spread("stripes", i) > 0.02 for i in range(8)) >= 6  # two colours


def test_scan_lists_objects_and_checks_the_class_set() -> None:
    src = ProceduralOccluders(count=12, size=32)
    index = src.scan(Occluders(), BadSampleLog())
    assert len(index.objects) == 12 and not index.backgrounds and index.classes == ["occluder"]
    rgb, mask = src.load_objects(index.objects[0].image, index.objects[:1])[0]
    assert rgb.shape[0] == 3 and mask.shape[0] == 1 and rgb.shape[1:] == mask.shape[1:]
    assert max(mask.shape[1:]) <= 32 and float(mask.sum()) > 0  # cropped to the polygon
    with pytest.raises(ClassSetError, match="matches none"):
        src.scan(ClassSet(names=["car"]), BadSampleLog())
    with pytest.raises(ValueError, match="unknown textures"):
        ProceduralOccluders(textures=["plaid"])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="vertices"):
        ProceduralOccluders(vertices=(2, 5))


def test_blind_batches_paste_occluders_onto_backgrounds(tmp_path: Path) -> None:
    bg = write_images(tmp_path / "bg", n=10)
    dm = BlindDataModule(
        [ProceduralOccluders(count=20, size=32), ImageFolder(str(bg))],
        Occluders(),
        image_size=32,
        batch_size=4,
        cutout_size=32,
    )
    dm.setup("fit")
    assert len(dm.banks["train"]) > 10 and set(dm.banks["train"].class_names) == {"occluder"}
    batch = dm.compose(next(iter(dm.train_dataloader())), train=True)[0]
    validate_blind_batch(batch)
    m = batch["overlay_mask"]
    assert float(m.sum()) > 0
    outside = (1 - m).bool().expand_as(batch["image"])
    assert torch.equal(batch["overlay"][outside], batch["image"][outside])
    assert (
        float((batch["overlay"] - batch["image"]).abs()[m.bool().expand_as(batch["image"])].mean())
        > 0.02
    )
