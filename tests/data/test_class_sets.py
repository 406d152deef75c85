from __future__ import annotations

import pytest

from blindkit.data.class_sets import GROUPS, ClassSet, normalise_name
from blindkit.data.errors import ClassSetError
from blindkit.registry import list_components

COCO_CATS = {
    1: "person",
    3: "car",
    4: "motorcycle",
    6: "bus",
    8: "truck",
    11: "fire hydrant",
    21: "cow",
    48: "fork",
}


def test_registered_class_sets_resolve_against_coco_names() -> None:
    import blindkit.components  # noqa: F401

    names = {e.name: e.obj for e in list_components("class_set")}
    for short, expected in {
        "car": ["car"],
        "person": ["person"],
        "fire-hydrant": ["fire hydrant"],
        "cow": ["cow"],
        "fork": ["fork"],
        "vehicles": ["car", "motorcycle", "bus", "truck"],
    }.items():
        cs = names[short]()
        assert sorted(cs.resolve(COCO_CATS).values()) == sorted(expected), short
    assert {"people", "animals", "cutlery", "classes"} <= set(names)


def test_combination_and_label() -> None:
    cs = ClassSet(names=["cow"], ids=[48], groups=["people"])
    assert cs.resolve(COCO_CATS) == {1: "person", 21: "cow", 48: "fork"}
    assert cs.name == "cow+person+#48"
    assert ClassSet(names=["car"], name="cars").name == "cars"
    assert ClassSet(names=["car"]) == ClassSet(names=["car"], name="other")


def test_group_members_may_be_missing_but_names_may_not() -> None:
    assert ClassSet(groups=["vehicles"]).resolve({3: "car", 99: "tree"}) == {3: "car"}
    with pytest.raises(ClassSetError, match=r"unknown 'bus'; the categories are: car \(3\)"):
        ClassSet(names=["bus"], groups=["vehicles"]).resolve({3: "car"})
    assert ClassSet(names=["bus", "car"]).resolve({3: "car"}, strict=False) == {3: "car"}


def test_errors() -> None:
    with pytest.raises(ClassSetError, match="at least one"):
        ClassSet()
    with pytest.raises(ClassSetError, match="unknown class group 'trees'; groups are animals"):
        ClassSet(groups=["trees"])
    with pytest.raises(ClassSetError, match="matches none of the categories: tree"):
        ClassSet(groups=["vehicles"]).resolve({99: "tree"})


def test_names_normalise() -> None:
    assert normalise_name(" Fire_Hydrant ") == normalise_name("fire-hydrant") == "fire hydrant"
    assert ClassSet(names=["Fire-Hydrant"]).matches("fire hydrant")
    assert all(normalise_name(g) == g for g in GROUPS)
