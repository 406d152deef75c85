from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

import blindkit.components  # noqa: F401
from blindkit.batch import validate_blind_batch
from blindkit.data import BadSampleLog, BlindDataModule, ClassSet, Source
from blindkit.data.recipe_data import datamodule_from_recipes
from blindkit.recipe import load_recipe, merge, validate_recipe
from blindkit.registry import list_components

REPO = Path(__file__).resolve().parents[2]
DATA_RECIPES = sorted((REPO / "recipes" / "data").glob("*.yaml"))


def test_data_recipes_exist() -> None:
    names = {p.stem for p in DATA_RECIPES}
    assert {"coco_person", "coco_car", "celeba_glasses", "cutout_folder"} <= names


@pytest.mark.parametrize("path", DATA_RECIPES, ids=lambda p: p.stem)
def test_data_recipe_validates_alone_and_with_a_model(path: Path) -> None:
    text = path.read_text()
    assert text.startswith("blindkit_recipe: 1")
    cfg = load_recipe(path)
    validate_recipe(cfg, str(path))
    validate_recipe(merge(load_recipe("experiments/tiny_blind"), cfg), "tiny_blind + " + path.stem)


def _retarget(path: Path, tmp_path: Path, paths: dict[str, str]) -> Path:
    """Copy a recipe with its data paths pointed at generated fixtures."""
    raw = yaml.safe_load(path.read_text())
    for src in raw["data"]["init_args"]["sources"]:
        for key, value in list(src["init_args"].items()):
            if key in paths:
                src["init_args"][key] = paths[key] if value else value
    for key in ("image_size", "batch_size"):
        raw["data"]["init_args"][key] = 32 if key == "image_size" else 2
    out = tmp_path / path.name
    out.write_text(yaml.safe_dump(raw))
    return out


def _batch(dm: Any) -> None:
    assert isinstance(dm, BlindDataModule)
    dm.setup("fit")
    validate_blind_batch(dm.on_after_batch_transfer(next(iter(dm.train_dataloader())), 0))


def test_celeba_recipe_runs_on_generated_masks(mask_dir: Path, tmp_path: Path) -> None:
    r = _retarget(
        REPO / "recipes/data/celeba_glasses.yaml",
        tmp_path,
        {"image_dir": str(mask_dir / "img"), "mask_dir": str(mask_dir / "mask")},
    )
    _batch(datamodule_from_recipes([str(r)]))


def test_cutout_recipe_runs_on_generated_cutouts(
    cutout_dir: Path, image_dir: Path, tmp_path: Path
) -> None:
    raw = yaml.safe_load((REPO / "recipes/data/cutout_folder.yaml").read_text())
    raw["data"]["init_args"]["sources"][0]["init_args"]["root"] = str(cutout_dir)
    raw["data"]["init_args"]["sources"][1]["init_args"]["root"] = str(image_dir)
    raw["data"]["init_args"].update(image_size=32, batch_size=2)
    r = tmp_path / "cutouts.yaml"
    r.write_text(yaml.safe_dump(raw))
    _batch(datamodule_from_recipes([str(r)]))


@pytest.mark.realdata
@pytest.mark.parametrize("name", ["coco_person", "coco_car", "coco_vehicles"])
def test_coco_recipes_on_coco128(name: str, coco128_root: Path, monkeypatch) -> None:
    monkeypatch.chdir(REPO)  # recipe paths are relative to the repository root
    dm = datamodule_from_recipes([f"data/{name}"])
    _batch(dm)


# --------------------------------------------------------------- registry smoke test
def _factories(coco_dir: Path, mask_dir: Path, cutout_dir: Path, image_dir: Path) -> dict[str, Any]:
    from blindkit.data import CocoInstances, CutoutFolder, ImageFolder, MaskFolder, ShapesSource

    return {
        "coco": (
            lambda: CocoInstances(str(coco_dir / "annotations.json"), str(coco_dir / "images")),
            ClassSet(names=["car"]),
        ),
        "mask-folder": (
            lambda: MaskFolder(str(mask_dir / "img"), str(mask_dir / "mask")),
            ClassSet(names=["eye_g"]),
        ),
        "cutout-folder": (lambda: CutoutFolder(str(cutout_dir)), ClassSet(names=["car"])),
        "image-folder": (lambda: ImageFolder(str(image_dir)), None),
        "shapes": (lambda: ShapesSource(4, 2, 4, 2, size=32), ClassSet(names=["shape"])),
    }


def test_every_registered_data_component_smoke(
    coco_dir: Path, mask_dir: Path, cutout_dir: Path, image_dir: Path
) -> None:
    factories = _factories(coco_dir, mask_dir, cutout_dir, image_dir)
    entries = [
        e
        for k in ("overlay_source", "mask_provider")
        for e in list_components(k)
        if e.origin == "blindkit"
    ]
    assert {e.name for e in entries} == set(factories), "add a factory for every new source"
    for e in entries:
        make, cs = factories[e.name]
        src = make()
        assert isinstance(src, e.obj) and isinstance(src, Source)
        idx = src.scan(cs, BadSampleLog())
        assert idx.backgrounds or idx.objects, e.name
    for e in list_components("class_set"):
        if e.origin == "blindkit" and e.name != "classes":
            cs = e.obj()
            assert isinstance(cs, ClassSet) and cs.names
    dm_entry = {e.name: e.obj for e in list_components("datamodule")}["blind-pairs"]
    assert dm_entry is BlindDataModule
