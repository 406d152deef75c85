"""Several COCO sets in one datamodule: incomplete sources, names, the data-size knob.

All on generated COCO folders (``conftest.make_coco``), seeded.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from blindkit.data import BadSampleLog, BlindDataModule, CocoInstances
from blindkit.data.class_sets import Person
from blindkit.recipe import RecipeError, load_recipe
from blindkit.recipe_check import check_recipe


def rect_poly(x0: float, y0: float, x1: float, y1: float) -> list[float]:
    return [x0, y0, x1, y0, x1, y1, x0, y1]


def _person_layout(n: int, first: int, people: bool = True) -> dict[int, list[Any]]:
    """``n`` images from id ``first``: each holds a person (and a dog) or only a dog."""
    out: dict[int, list[Any]] = {}
    for i in range(first, first + n):
        objs: list[Any] = [("dog", rect_poly(2, 2, 12, 12), 0)]
        if people:
            objs.append(("person", rect_poly(20, 8, 44, 44), 0))
        out[i] = objs
    return out


def _src(root: Path, **kw: Any) -> CocoInstances:
    return CocoInstances(str(root / "annotations.json"), str(root / "images"), min_area=16, **kw)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_incomplete_source_never_yields_a_background(
    make_coco: Callable[..., Path], seed: int
) -> None:
    # Half its images hold no annotated person: a complete source calls them backgrounds, an
    # incomplete one (only some objects annotated) never does, and keeps its naturals/cut-outs.
    layout = {**_person_layout(6, 1, people=True), **_person_layout(6, 50, people=False)}
    root = make_coco("partial", layout, seed)
    full = _src(root).scan(Person(), BadSampleLog())
    part = _src(root, complete=False).scan(Person(), BadSampleLog())
    assert len(full.backgrounds) == 6
    assert part.backgrounds == []
    assert [r.key for r in part.naturals] == [r.key for r in full.naturals]
    assert [o.object_id for o in part.objects] == [o.object_id for o in full.objects]
    dm = BlindDataModule(
        [
            _src(make_coco("bg", _person_layout(8, 200, people=False), seed), name="bg"),
            _src(root, name="partial", complete=False),
        ],
        Person(),
        image_size=32,
        batch_size=2,
        held_out=None,
        seed=seed,
    )
    dm.scan()
    names = {src.name for src, _ in dm.train_split.backgrounds + dm.val_split.backgrounds}
    assert names == {"bg"}
    assert "partial: train 0 /" in dm.describe()


def test_two_sources_of_one_name_are_refused(make_coco: Callable[..., Path]) -> None:
    a, b = make_coco("a"), make_coco("b")  # both annotations.json: both named "annotations"
    with pytest.raises(
        ValueError, match=r"sources\[0\] and sources\[1\] are both named 'annotations'"
    ):
        BlindDataModule([_src(a), _src(b)], Person(), image_size=32)
    BlindDataModule([_src(a, name="a"), _src(b, name="b")], Person(), image_size=32)


def test_describe_gives_each_source_its_counts(make_coco: Callable[..., Path]) -> None:
    a = make_coco("a", {**_person_layout(5, 1), **_person_layout(3, 20, people=False)})
    b = make_coco("b", _person_layout(4, 40))
    dm = BlindDataModule(
        [_src(a, name="a"), _src(b, name="b", complete=False)],
        Person(),
        image_size=32,
        held_out=None,
        background_sources=["a"],
    )
    dm.scan()
    text = dm.describe()
    lines = text.splitlines()
    assert len(lines) == 3
    tr, va = dm.train_split, dm.val_split
    total = [len(tr.backgrounds), len(tr.naturals), len(tr.objects)]
    per = [[int(x) for x in re.findall(r"train (\d+) / (\d+) / (\d+)", ln)[0]] for ln in lines[1:]]
    assert [sum(col) for col in zip(*per, strict=True)] == total
    assert per[1][0] == 0 and per[1][1] == len([1 for s, _ in tr.naturals if s.name == "b"])
    assert len(va.naturals) + len(tr.naturals) == 9


@pytest.mark.parametrize("n", [1, 3, 7])
def test_max_class_images_keeps_whole_images(make_coco: Callable[..., Path], n: int) -> None:
    # Two persons per image: the subset is by image, so cut-outs come in pairs.
    layout = {
        i: [("person", rect_poly(2, 2, 20, 40), 0), ("person", rect_poly(30, 4, 60, 44), 0)]
        for i in range(1, 11)
    }
    layout.update(_person_layout(4, 30, people=False))
    root = make_coco("many", layout)

    def scan(seed: int, k: int | None) -> BlindDataModule:
        dm = BlindDataModule(
            [_src(root, name="m")],
            Person(),
            image_size=32,
            held_out=None,
            max_class_images=k,
            seed=seed,
        )
        dm.scan()
        return dm

    full = scan(0, None)
    held_keys = {r.key for _, r in full.val_split.naturals}
    n_train = len(full.train_split.naturals)
    dm = scan(0, n)
    keys = {r.key for _, r in dm.train_split.naturals}
    assert len(keys) == min(n, n_train)
    assert {o.image.key for _, o in dm.train_split.objects} == keys
    assert len(dm.train_split.objects) == 2 * len(keys)
    assert {r.key for _, r in dm.val_split.naturals} == held_keys  # held-out untouched
    assert len(dm.train_split.backgrounds) == len(full.train_split.backgrounds)
    assert keys == {r.key for _, r in scan(0, n).train_split.naturals}  # seeded
    if n < n_train - 1:
        others = [{r.key for _, r in scan(s, n).train_split.naturals} for s in range(1, 6)]
        assert any(o != keys for o in others)
    with pytest.raises(ValueError, match="max_class_images must be >= 1"):
        BlindDataModule([_src(root)], Person(), image_size=32, max_class_images=0)


def _recipe(tmp_path: Path, coco: Path, sources: list[dict[str, Any]], **data: Any) -> Path:
    doc = load_recipe("experiments/tiny_blind")
    doc["data"] = {
        "class_path": "blind-pairs",
        "init_args": {"sources": sources, "class_set": {"class_path": "person"}, **data},
    }
    doc["blindkit_recipe"] = 1
    path = tmp_path / "r.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _coco(root: Path, **kw: Any) -> dict[str, Any]:
    init = {"annotation_file": str(root / "annotations.json"), "image_dir": str(root / "images")}
    return {"class_path": "coco", "init_args": {**init, **kw}}


@pytest.fixture
def two_cocos(make_coco: Callable[..., Path]) -> tuple[Path, Path]:
    return make_coco("a"), make_coco("b", seed=1)


def test_validate_refuses_unknown_background_source(
    tmp_path: Path, two_cocos: tuple[Path, Path]
) -> None:
    a, b = two_cocos
    good = _recipe(tmp_path, a, [_coco(a, name="a"), _coco(b, name="b")], background_sources=["a"])
    check_recipe([str(good)])
    bad = _recipe(tmp_path, a, [_coco(a, name="a"), _coco(b, name="b")], background_sources=["c"])
    with pytest.raises(
        RecipeError, match=r"background_sources\[0\]: no source is named 'c'; the sources are a, b"
    ):
        check_recipe([str(bad)])


def test_validate_refuses_two_sources_of_one_name(
    tmp_path: Path, two_cocos: tuple[Path, Path]
) -> None:
    a, b = two_cocos
    bad = _recipe(tmp_path, a, [_coco(a), _coco(b)])  # both named after annotations.json
    with pytest.raises(
        RecipeError, match=r"r\.yaml: .*sources\[0\] and sources\[1\] are both named 'annotations'"
    ):
        check_recipe([str(bad)])
