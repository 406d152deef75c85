"""The segmenter-masks plugin: masks from a user's callable, for images without annotations."""

from __future__ import annotations

import sys
import types
from pathlib import Path

import pytest
import torch
from blindkit_segmasks import ColourRange, Segmenter, SegmenterMasks
from extending_helpers import write_blob_photos, write_images
from jsonargparse import ArgumentParser

from blindkit.batch import validate_blind_batch
from blindkit.data import BadSampleLog, BlindDataModule, ClassSet, ImageFolder, MaskError, Source
from blindkit.registry import REGISTRY

YELLOW = (0.95, 0.95, 0.1)
RANGE = ColourRange([0.75, 0.75, 0.0], [1.0, 1.0, 0.35])


def test_registered_as_a_mask_provider() -> None:
    entry = {e.name: e for e in REGISTRY.list("mask_provider")}["segmenter-masks"]
    assert entry.obj is SegmenterMasks and issubclass(entry.obj, Source)
    assert entry.origin.startswith("plugin:segmasks")
    assert isinstance(RANGE, Segmenter)


def test_scan_splits_on_the_segmenters_masks(tmp_path: Path) -> None:
    photos = write_blob_photos(tmp_path / "photos", YELLOW, n=8)
    src = SegmenterMasks(str(photos), RANGE, class_name="hi-vis", min_area=20)
    index = src.scan(ClassSet(names=["hi-vis"]), BadSampleLog())
    assert sorted(r.key for r in index.naturals) == ["0.png", "2.png", "4.png", "6.png"]
    assert sorted(r.key for r in index.backgrounds) == ["1.png", "3.png", "5.png", "7.png"]
    assert len(index.objects) == 4  # one disc each
    image, mask = src.load_natural(index.naturals[0])
    disc = mask[0] > 0
    assert 200 < int(disc.sum()) < 300  # a radius-9 disc
    assert bool((image[:, disc].mean(1) > torch.tensor([0.8, 0.8, -1])).all())  # yellow inside
    rgb, m = src.load_objects(index.naturals[0], index.objects[:1])[0]
    assert m.shape[1:] == (19, 19) and rgb.shape == (3, 19, 19)


def test_cache_dir_is_written_then_reused(tmp_path: Path) -> None:
    photos = write_blob_photos(tmp_path / "photos", YELLOW, n=4)
    calls: list[int] = []

    def counting(image: torch.Tensor) -> torch.Tensor:
        calls.append(1)
        return RANGE(image)

    cache = tmp_path / "cache"
    first = SegmenterMasks(str(photos), counting, "hi-vis", min_area=20, cache_dir=str(cache))
    first.scan(ClassSet(names=["hi-vis"]), BadSampleLog())
    assert len(calls) == 4 and len(list(cache.glob("*.mask.png"))) == 4
    again = SegmenterMasks(str(photos), counting, "hi-vis", min_area=20, cache_dir=str(cache))
    index = again.scan(ClassSet(names=["hi-vis"]), BadSampleLog())
    assert len(calls) == 4 and len(index.naturals) == 2  # read back, not segmented again


def test_bad_segmenter_output_names_the_file(tmp_path: Path) -> None:
    photos = write_blob_photos(tmp_path / "photos", YELLOW, n=2)
    wrong = SegmenterMasks(str(photos), lambda x: torch.zeros(5, 5), "hi-vis")
    with pytest.raises(MaskError, match=r"0\.png: segmenter .* returned shape \(5, 5\)"):
        wrong.scan(ClassSet(names=["hi-vis"]), BadSampleLog())

    def broken(x: torch.Tensor) -> torch.Tensor:
        raise RuntimeError("model exploded")

    skip = BadSampleLog("skip")
    index = SegmenterMasks(str(photos), broken, "hi-vis").scan(ClassSet(names=["hi-vis"]), skip)
    assert not index.naturals and len(skip.skipped) == 2 and "model exploded" in skip.skipped[0]


def green(image: torch.Tensor) -> torch.Tensor:
    """A user's segmenter (the return annotation lets jsonargparse accept it by import path)."""
    return image[1] > 0.5


def test_recipe_style_configuration_of_segmenters() -> None:
    module = types.ModuleType("bk_user_segmenter")
    module.segment = green  # type: ignore[attr-defined]
    sys.modules["bk_user_segmenter"] = module
    try:
        parser = ArgumentParser(exit_on_error=False)
        parser.add_class_arguments(SegmenterMasks, "src")
        for seg in (
            "bk_user_segmenter.segment",  # a plain function, by import path
            {
                "class_path": "blindkit_segmasks.ColourRange",
                "init_args": {"lower": [0, 0, 0], "upper": [1, 1, 1]},
            },
        ):
            cfg = parser.parse_object(
                {"src": {"image_dir": "x", "segmenter": seg, "class_name": "c"}}
            )
            assert callable(parser.instantiate(cfg).src.segmenter)
    finally:
        del sys.modules["bk_user_segmenter"]


def test_blind_batches_from_unannotated_photos(tmp_path: Path) -> None:
    photos = write_blob_photos(tmp_path / "photos", YELLOW, n=12)
    dm = BlindDataModule(
        [
            SegmenterMasks(str(photos), RANGE, "hi-vis", min_area=20),
            ImageFolder(str(write_images(tmp_path / "bg"))),
        ],
        ClassSet(names=["hi-vis"]),
        image_size=32,
        batch_size=4,
        cutout_size=32,
        natural_ratio=0.5,
    )
    dm.setup("fit")
    batch = dm.compose(next(iter(dm.train_dataloader())), train=False)[0]
    validate_blind_batch(batch)
    assert "natural" in batch and float(batch["natural_mask"].sum()) > 0
    assert float(batch["overlay_mask"].sum()) > 0
