"""Lazy image verification: setup reads no image; a bad one is handled when first read."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import pytest
import torch

from blindkit.data import BlindDataModule, CocoInstances, Overlay
from blindkit.data import source as source_module
from blindkit.data.class_sets import Car
from blindkit.data.errors import BadImageError
from blindkit.data.source import HeldOutSplit

BAD = "000000000002.png"  # a background (Z_c) of the fake COCO set


def _dm(root: Path, **kw: Any) -> BlindDataModule:
    kw.setdefault("held_out", HeldOutSplit(0.0))
    kw.setdefault("batch_size", 2)
    src = CocoInstances(str(root / "annotations.json"), str(root / "images"))
    return BlindDataModule(
        sources=[src], class_set=Car(), image_size=32, augment=False, overlay=Overlay(seed=0), **kw
    )


@pytest.fixture
def reads(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Every image file read through the sources, in order."""
    seen: list[str] = []
    real = source_module.read_image

    def spy(path: Any) -> torch.Tensor:
        seen.append(Path(path).name)
        return real(path)

    monkeypatch.setattr(source_module, "read_image", spy)
    return seen


def _epoch(dm: BlindDataModule) -> list[dict[str, Any]]:
    return [dm.on_after_batch_transfer(b, 0) for b in dm.train_dataloader()]


def test_setup_reads_no_image_and_builds_banks_on_first_use(coco_dir: Path, reads) -> None:
    dm = _dm(coco_dir)
    dm.setup("fit")
    assert reads == [] and "train" not in dm.banks
    assert len(dm.train_set) == 3  # backgrounds 2, 3, 7: not decoded yet
    assert len(dm.banks["train"]) == 1 and reads == ["000000000001.png"]  # read now


def test_corrupt_image_mid_epoch_is_skipped_counted_once_and_not_reread(
    coco_dir: Path, reads
) -> None:
    (coco_dir / "images" / BAD).write_bytes(b"\x89PNG\r\n\x1a\n broken")
    dm = _dm(coco_dir, on_bad_sample="skip", batch_size=1)  # every sample is read each epoch
    dm.setup("fit")
    assert reads == []
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        batches = _epoch(dm)
    msgs = [str(w.message) for w in rec if "bad sample" in str(w.message)]
    assert len(msgs) == 1 and "skipped 1 bad sample(s)" in msgs[0]
    assert f"{BAD}: not a readable image" in msgs[0] and "reading images" in msgs[0]
    assert sum(len(b["image"]) for b in batches) == 3  # the bad one replaced by a good one
    assert all(b["overlay"].shape[1:] == (3, 32, 32) for b in batches)
    assert "bad_samples" not in batches[0]
    assert len(dm.bad.skipped) == 1 and BAD in dm.bad.skipped[0]
    n_bad_reads = reads.count(BAD)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        for _ in range(3):
            _epoch(dm)
    assert not [w for w in rec if "bad sample" in str(w.message)]
    assert reads.count(BAD) == n_bad_reads == 1 and len(dm.bad.skipped) == 1


def test_reports_travel_from_a_worker(coco_dir: Path) -> None:
    (coco_dir / "images" / BAD).write_bytes(b"junk")
    dm = _dm(coco_dir, on_bad_sample="skip", num_workers=1, batch_size=1)
    dm.setup("fit")
    with pytest.warns(UserWarning, match=r"skipped 1 bad sample\(s\)"):
        n = sum(len(b["image"]) for b in _epoch(dm))
    assert n == 3  # the bad one was replaced by a good one
    assert dm._checked["train"].bad  # the main copy knows it: later workers skip it unread


def test_raise_policy_raises_the_same_error_when_read(coco_dir: Path) -> None:
    (coco_dir / "images" / BAD).write_bytes(b"junk")
    dm = _dm(coco_dir)
    dm.setup("fit")  # nothing read yet
    with pytest.raises(BadImageError, match=rf"{BAD}: not a readable image"):
        for i in range(len(dm.train_set)):
            dm.train_set[i]


def test_wrong_size_natural_is_skipped_when_read(coco_dir: Path) -> None:
    import cv2
    import numpy as np

    cv2.imwrite(str(coco_dir / "images" / "000000000001.png"), np.zeros((10, 10, 3), np.uint8))
    dm = _dm(coco_dir, on_bad_sample="skip", natural_ratio=1.0)
    dm.setup("fit")
    nat = dm.train_naturals
    assert nat is not None
    with pytest.warns(UserWarning, match=r"image is 10x10 but .* says 48x64"):
        items = [nat[i] for i in range(len(nat))]
        dm._note_bad(None)
    assert all(it["natural"].shape == (3, 32, 32) for it in items)


def test_every_image_bad_is_one_error(coco_dir: Path) -> None:
    for f in (coco_dir / "images").glob("*.png"):
        f.write_bytes(b"junk")
    dm = _dm(coco_dir, on_bad_sample="skip")
    dm.setup("fit")
    with pytest.raises(Exception, match=r"every one of the 3 train samples failed to load"):
        dm.train_set[0]
