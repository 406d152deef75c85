"""Build a recipe's datamodule outside ``blindkit fit`` (for ``blindkit data`` commands)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import lightning.pytorch as pl
from jsonargparse import ArgumentParser

from blindkit.recipe import RecipeError, load_recipe, merge

__all__ = ["datamodule_from_recipes"]


def datamodule_from_recipes(
    recipes: Sequence[str], init_args: Mapping[str, Any] | None = None
) -> pl.LightningDataModule:
    """Merge recipes (later ones win, as ``--config A --config B``) and build their ``data``.

    Args:
        recipes: recipe files or shipped names.
        init_args: overrides of the data's ``init_args``, merged last (as ``--data.init_args.K``).

    Raises:
        RecipeError: no recipe has a ``data`` section, or it does not parse.
    """
    merged: dict[str, Any] = {}
    for r in recipes:
        merged = merge(merged, load_recipe(r))
    if init_args:
        merged = merge(merged, {"data": {"init_args": dict(init_args)}})
    node = merged.get("data")
    where = " + ".join(recipes)
    if not isinstance(node, dict) or "class_path" not in node:
        raise RecipeError(f"{where}: needs a 'data' section with a class_path")
    parser = ArgumentParser(exit_on_error=False)
    parser.add_subclass_arguments(pl.LightningDataModule, "data")
    try:
        cfg = parser.parse_object({"data": node})
        instantiate = getattr(parser, "instantiate", None) or parser.instantiate_classes
        data = instantiate(cfg).data
    except Exception as exc:  # jsonargparse raises several types; give one line
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RecipeError(f"{where}: data: {first}") from exc
    if not isinstance(data, pl.LightningDataModule):
        raise RecipeError(f"{where}: data is not a LightningDataModule")
    return data
