from __future__ import annotations

from pathlib import Path

import pytest

from blindkit.cli import main as blindkit_main
from blindkit.evaluation import evaluate, validate


def validate_file(path: Path) -> dict:
    import json

    metrics = json.loads(path.read_text())
    validate(metrics)
    return metrics


@pytest.mark.realdata
def test_evaluate_on_a_coco128_overlay_set(
    coco128_root: Path, tiny_ckpts: dict[str, Path], tmp_path: Path
) -> None:
    rc = blindkit_main(
        [
            "data",
            "overlay-set",
            "--annotations",
            str(coco128_root / "annotations" / "instances_train2017.json"),
            "--images",
            str(coco128_root / "train2017"),
            "--classes",
            "person",
            "--n",
            "8",
            "--size",
            "64",
            "--out",
            str(tmp_path / "set"),
            "--no-progress",
        ]
    )
    assert rc == 0
    metrics = evaluate(
        tiny_ckpts["blind"],
        tmp_path / "set",
        baseline_ckpt=tiny_ckpts["vqvae"],
        out_dir=tmp_path / "eval",
        progress=False,
    )
    validate(metrics)
    person = metrics["classes"]["person"]
    assert person["n_images"] == 8 and metrics["data"]["size"] == [64, 64]
    # Real photos: mask-given inpainting is far closer to x_c inside M than x_c' is.
    assert (
        person["images"]["telea"]["inside"]["mse"] < person["images"]["identity"]["inside"]["mse"]
    )
    assert (tmp_path / "eval" / "grid_person.png").is_file()


@pytest.mark.realdata
@pytest.mark.parametrize("recipe", ["coco_person_blind", "coco_car_blind"])
def test_evaluate_config_on_a_shipped_blind_recipe(
    recipe: str,
    coco128_root: Path,
    tiny_ckpts: dict[str, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``evaluate --config`` composes the recipe's pairs as training does (was: 'batch has no
    overlay' on every real-data recipe)."""
    monkeypatch.chdir(Path(__file__).resolve().parents[2])  # the recipes' paths are relative
    rc = blindkit_main(
        [
            "evaluate",
            "--ckpt",
            str(tiny_ckpts["blind"]),
            "--config",
            recipe,
            "--out",
            str(tmp_path),
            "--max-images",
            "8",
            "--no-progress",
        ]
    )
    assert rc == 0
    metrics = validate_file(tmp_path / "metrics.json")
    assert metrics["classes"]["all"]["n_images"] == 8
