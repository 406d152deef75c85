"""Real-data tier: the COCO128 recipes of docs/realdata.md evaluate on held-out images only."""

from __future__ import annotations

from pathlib import Path

import pytest

from blindkit.data import BlindDataModule, HeldOutSplit, OverlaySet
from blindkit.data.overlay_set_make import make_overlay_set
from blindkit.data.recipe_data import datamodule_from_recipes

pytestmark = pytest.mark.realdata

REPO = Path(__file__).resolve().parents[2]
# What docs/realdata.md states: 25 % of the images by hash, seed 1, for both recipes.
DOCUMENTED = HeldOutSplit(fraction=0.25, seed=1)


@pytest.mark.parametrize(
    ("recipe", "cls"),
    [
        ("coco_person_blind", "person"),
        ("coco_car_blind", "car"),
        ("coco_all_person_blind", "person"),
        ("coco_all_car_blind", "car"),
    ],
)
def test_overlay_set_holds_only_held_out_images(
    coco128_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, recipe: str, cls: str
) -> None:
    if "coco_all" in recipe:
        for name in ("coco_mini", "coco_person1k"):
            if not (coco128_root.parent / name / "annotations" / "instances.json").is_file():
                pytest.skip(f"real-data tier: {coco128_root.parent / name} is absent")
    monkeypatch.chdir(REPO)  # the recipes' paths are relative to the repository root
    dm = datamodule_from_recipes([recipe])
    assert isinstance(dm, BlindDataModule) and dm.size == (64, 64)
    dm.scan()
    train_keys = {r.key for _, r in dm.train_split.backgrounds + dm.train_split.naturals}
    assert train_keys and not any(DOCUMENTED(k) for k in train_keys)
    root = make_overlay_set(dm, tmp_path / cls, n=8, seed=0)
    ds = OverlaySet(root)
    assert ds.classes == [cls] and len(ds) == 8
    for i in range(len(ds)):
        rec = ds.record(i)
        assert DOCUMENTED(rec["image"]), rec["image"]
        assert rec["objects"] and all(DOCUMENTED(o["image"]) for o in rec["objects"]), rec
        assert rec["image"] not in train_keys
