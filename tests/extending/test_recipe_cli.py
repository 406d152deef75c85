"""``blindkit recipe list | show | validate`` and ``compose``: outputs and one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from extending_helpers import REPO, write_coco

from blindkit.cli import main
from blindkit.data.source import Source
from blindkit.recipe import RecipeError, find_recipe, load_recipe


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, list[str]]:
    code = main(["recipe", *argv])
    cap = capsys.readouterr()
    return code, cap.out, [ln for ln in cap.err.splitlines() if ln.startswith("blindkit: error:")]


def _coco_recipe(tmp_path: Path, class_set: str, **trainer: object) -> Path:
    coco = write_coco(tmp_path / "coco", ["person", "car"], per_class=2, empty=3)
    recipe = {
        "blindkit_recipe": 1,
        "compose": ["model/blind_cpu", "trainer/smoke"],
        "trainer": dict(trainer),
        "data": {
            "class_path": "blind-pairs",
            "init_args": {
                "sources": [
                    {
                        "class_path": "coco",
                        "init_args": {
                            "annotation_file": str(coco / "annotations.json"),
                            "image_dir": str(coco / "images"),
                        },
                    }
                ],
                "class_set": yaml.safe_load(class_set),
            },
        },
    }
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump(recipe, sort_keys=False))
    return path


def test_list_and_show(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, _ = _run(capsys, "list")
    assert code == 0
    names = [ln.split()[0] for ln in out.splitlines()]
    assert {"quickstart", "model/blind_cpu", "trainer/ddp", "experiments/face_hats_blind"} <= set(
        names
    )
    line = next(ln for ln in out.splitlines() if ln.startswith("trainer/smoke "))
    assert "Two steps on the CPU" in line  # the recipe's first comment line
    code, out, _ = _run(capsys, "show", "face_hats_blind")
    assert code == 0 and out == (REPO / "recipes/experiments/face_hats_blind.yaml").read_text()
    code, out, _ = _run(capsys, "show", "face_hats_blind", "--resolved")
    resolved = yaml.safe_load(out)
    assert resolved["blindkit_recipe"] == 1 and "compose" not in resolved
    assert resolved["data"]["init_args"]["class_set"]["init_args"]["names"] == ["hat"]
    assert (
        resolved["data"]["init_args"]["sources"][0]["class_path"]
        == "blindkit.data.folders.MaskFolder"
    )
    code, _, err = _run(capsys, "show", "face_hat_blind")
    assert code == 2 and len(err) == 1 and "did you mean experiments/face_hats_blind" in err[0]


def test_validate_ok_and_class_names_against_coco(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    good = _coco_recipe(tmp_path, "{class_path: classes, init_args: {names: [car]}}")
    code, out, err = _run(capsys, "validate", str(good), "model/blind", "trainer/gpu")
    assert code == 0 and not err
    assert out.splitlines() == [f"ok: {good}", "ok: model/blind", "ok: trainer/gpu"]
    bad = _coco_recipe(tmp_path, "{class_path: classes, init_args: {names: [cars]}}")
    code, _, err = _run(capsys, "validate", str(bad))
    assert code == 2 and len(err) == 1
    assert "data.init_args.class_set: class set 'cars': 'cars' is not a category" in err[0]
    assert "person (1), car (2)" in err[0]


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (
            lambda r: r["data"]["init_args"]["sources"][0]["init_args"].update(
                image_dir="nowhere/images"
            ),
            "data.init_args.sources[0].init_args.image_dir: folder 'nowhere/images' does not exist",
        ),
        (
            lambda r: r["data"]["init_args"].update(batch_sise=4),
            "unknown key 'data.init_args.batch_sise' for blindkit.data.datamodule.BlindDataModule (did you mean 'batch_size'?)",
        ),
        (lambda r: r["trainer"].update(max_steps="many"), "trainer.max_steps"),
        (lambda r: r.update(blindkit_recipe=2), "blindkit_recipe: 2 is not supported"),
        (
            lambda r: r.update(compose=["model/blind_cpuu"]),
            "compose: no recipe file or shipped recipe named 'model/blind_cpuu'",
        ),
    ],
    ids=["missing-path", "misspelt-key", "wrong-type", "version", "compose-name"],
)
def test_validate_errors_are_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, edit, expected
) -> None:
    path = _coco_recipe(tmp_path, "{class_path: car}")
    recipe = yaml.safe_load(path.read_text())
    edit(recipe)
    path.write_text(yaml.safe_dump(recipe, sort_keys=False))
    code, out, err = _run(capsys, "validate", str(path))
    assert code == 2 and not out and len(err) == 1, err
    assert str(path) in err[0] and expected in err[0], err[0]


def test_combine_merges_in_order(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _run(
        capsys, "validate", "--combine", "experiments/tiny_blind", "model/nonblind_cpu"
    )
    assert code == 0 and not err
    merged = load_recipe("experiments/tiny_blind") | {
        "model": load_recipe("model/nonblind_cpu")["model"]
    }
    assert merged["model"]["class_path"] == "blindkit.tasks.vqvae.VQVAETask"


def test_compose_relative_paths_and_cycles(tmp_path: Path) -> None:
    (tmp_path / "base.yaml").write_text("blindkit_recipe: 1\ntrainer: {max_steps: 7, devices: 1}\n")
    (tmp_path / "top.yaml").write_text(
        "blindkit_recipe: 1\ncompose: [base, trainer/cpu]\ntrainer: {max_steps: 9}\n"
    )
    cfg = load_recipe(tmp_path / "top.yaml")
    assert (
        cfg["trainer"]["max_steps"] == 9 and cfg["trainer"]["devices"] == 1
    )  # later wins, key by key
    assert cfg["trainer"]["precision"] == "auto"  # from the shipped trainer/cpu
    (tmp_path / "a.yaml").write_text("blindkit_recipe: 1\ncompose: [b]\n")
    (tmp_path / "b.yaml").write_text("blindkit_recipe: 1\ncompose: [a.yaml]\n")
    with pytest.raises(
        RecipeError, match=r"recipes include each other: .*a\.yaml -> .*b\.yaml -> .*a\.yaml"
    ):
        load_recipe(tmp_path / "a.yaml")
    (tmp_path / "c.yaml").write_text("blindkit_recipe: 1\ncompose: {model: x}\n")
    with pytest.raises(RecipeError, match="compose: must be a list"):
        load_recipe(tmp_path / "c.yaml")
    assert find_recipe("coco_vehicles_blind").name == "coco_vehicles_blind.yaml"


class KwargsSource(Source):
    """A source whose constructor takes ``**kwargs`` (its keys cannot be checked)."""

    def __init__(self, root: str = ".", **kwargs: object) -> None:
        super().__init__("kw")

    def scan(self, class_set, bad):  # pragma: no cover - never scanned here
        raise NotImplementedError


def test_validate_notes_keys_a_kwargs_constructor_cannot_check(tmp_path, capsys) -> None:
    from blindkit.registry import REGISTRY

    REGISTRY.register("overlay_source", "kwargs-test-source")(KwargsSource)
    try:
        path = tmp_path / "kw.yaml"
        path.write_text(
            "blindkit_recipe: 1\n"
            "data:\n  class_path: blind-pairs\n  init_args:\n"
            "    sources: [{class_path: kwargs-test-source, dict_kwargs: {roott: x}}]\n"
            "    class_set: {class_path: car}\n"
        )
        assert main(["recipe", "validate", str(path)]) == 0
        err = capsys.readouterr().err
        assert "takes **kwargs, so 'roott' cannot be checked" in err
        assert "data.init_args.sources[0].dict_kwargs" in err
    finally:
        REGISTRY.unregister("overlay_source", "kwargs-test-source")


def test_validate_checks_class_names_of_plugin_sources(tmp_path) -> None:
    """A plugin source lists its classes (Source.list_categories): a misspelt class set fails
    at validate, naming what the source offers, not mid-setup."""
    import cv2
    import numpy as np

    from blindkit.recipe_check import check_recipe

    (tmp_path / "bg").mkdir()
    cv2.imwrite(str(tmp_path / "bg" / "a.png"), np.zeros((16, 16, 3), np.uint8))

    def recipe(names: list[str]) -> Path:
        path = tmp_path / "occ.yaml"
        path.write_text(
            yaml.safe_dump(
                {
                    "blindkit_recipe": 1,
                    "data": {
                        "class_path": "blind-pairs",
                        "init_args": {
                            "sources": [
                                {"class_path": "procedural-occluders", "init_args": {"count": 4}},
                                {
                                    "class_path": "image-folder",
                                    "init_args": {"root": str(tmp_path / "bg")},
                                },
                            ],
                            "class_set": {"class_path": "classes", "init_args": {"names": names}},
                        },
                    },
                }
            )
        )
        return path

    check_recipe([recipe(["occluder"])])
    with pytest.raises(RecipeError, match=r"'occludr' is not a category .*occluders: occluder"):
        check_recipe([recipe(["occludr"])])
