"""Build a recipe's datamodule outside ``blindkit fit`` (for ``blindkit data`` commands).

A thin name for :func:`blindkit.engine.build_datamodule`, which every command uses.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import lightning.pytorch as pl

__all__ = ["datamodule_from_recipes"]


def datamodule_from_recipes(
    recipes: Sequence[str], init_args: Mapping[str, Any] | None = None
) -> pl.LightningDataModule:
    """Merge recipes (later ones win, as ``--config A --config B``) and build their ``data``.

    Args:
        recipes: recipe files or shipped names.
        init_args: overrides of the data's ``init_args``, applied last (as ``--data.init_args.K``).

    Raises:
        RecipeError: no recipe has a ``data`` section, or it does not parse.
    """
    from blindkit.engine import build_datamodule

    overrides = {f"data.init_args.{k}": v for k, v in (init_args or {}).items()}
    return build_datamodule(recipes, overrides)
