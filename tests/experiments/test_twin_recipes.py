"""Non-blind twins are their blind recipes with only the model changed.

A blind/non-blind comparison means something only when the two trainings differ in the
objective alone: the same data, split, resizing, steps, seed and network.
"""

from __future__ import annotations

import json
from typing import Any

import pytest

from blindkit.recipe import list_recipes, load_recipe

TWINS = sorted(
    (n[: -len("_nonblind")] + "_blind", n)
    for n in list_recipes()
    if n.endswith("_nonblind") and n[: -len("_nonblind")] + "_blind" in list_recipes()
)


def _flat(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, dict):
        out: dict[str, Any] = {}
        for k, v in node.items():
            out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: json.dumps(node, sort_keys=True)}


def test_every_shipped_twin_is_found() -> None:
    names = {b for b, _ in TWINS}
    assert {
        "experiments/coco_person_blind",
        "experiments/coco_all_person_blind",
        "experiments/coco_all_car_blind",
        "experiments/coco_car_blind",
        "experiments/carpark_pretrain_blind",
    } <= names


@pytest.mark.parametrize(("blind", "twin"), TWINS, ids=[t for _, t in TWINS])
def test_twin_differs_from_its_blind_recipe_only_in_the_objective(blind: str, twin: str) -> None:
    b, n = _flat(load_recipe(blind)), _flat(load_recipe(twin))
    outside = sorted(
        k for k in set(b) | set(n) if not k.startswith("model.") and b.get(k) != n.get(k)
    )
    assert outside == [], f"{twin} differs from {blind} outside the model at {outside}"
    net = sorted(
        k for k in set(b) | set(n) if k.startswith("model.init_args.net.") and b.get(k) != n.get(k)
    )
    assert net == [], f"{twin}'s network differs from {blind}'s at {net}"
    assert n["model.class_path"] != b["model.class_path"]
    shared = [k for k in n if k.startswith("model.init_args.") and k in b]
    assert all(n[k] == b[k] for k in shared), [k for k in shared if n[k] != b[k]]
