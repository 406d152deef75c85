"""Recipe files as YAML: the safe loader, its limits, and the error every recipe check raises.

Recipes are read only with :class:`RecipeLoader`, a ``yaml.SafeLoader`` that also refuses a
key given twice in one mapping and non-hashable keys; :func:`check_structure` then refuses
non-string keys and "billion laughs" alias bombs before anything walks the tree.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from blindkit.errors import BlindkitError

__all__ = ["MAX_EXPANDED_NODES", "RecipeError", "RecipeLoader", "check_structure", "yaml_reason"]


class RecipeError(BlindkitError, ValueError):
    """A recipe is malformed; the message is one line naming the file and the key."""


class RecipeLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping.

    Plain YAML keeps the last value, silently dropping the first.
    """

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, Any] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            try:
                hash(key)
            except TypeError:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} is not a string; quote it", key_node.start_mark
                ) from None
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None,
                    None,
                    f"key {key!r} is given twice in one mapping (first on line "
                    f"{seen[key].line + 1}); keep one",
                    key_node.start_mark,
                )
            seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep=deep)


def yaml_reason(exc: yaml.YAMLError) -> str:
    """``line L, column C: PROBLEM`` of a YAML error (its first line is often only context)."""
    problem = getattr(exc, "problem", None)
    mark = getattr(exc, "problem_mark", None)
    if problem:
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        return f"{where}{problem}"
    return str(exc).splitlines()[0] if str(exc).strip() else type(exc).__name__


#: Nodes a recipe may hold once its YAML aliases are expanded: a few hundred is usual; a
#: "billion laughs" of nested aliases reaches millions in a few hundred bytes.
MAX_EXPANDED_NODES = 100_000


def check_structure(data: dict[str, Any], path: Path) -> None:
    """Refuse non-string keys and alias bombs, before anything walks the tree."""
    sizes: dict[int, int] = {}

    def size(node: Any, where: str) -> int:
        key = id(node)
        if key in sizes:  # a shared (aliased) node: counted again, walked once
            return sizes[key]
        sizes[key] = 1  # guards against a node that contains itself
        total = 1
        if isinstance(node, dict):
            for k, v in node.items():
                if not isinstance(k, str):
                    raise RecipeError(
                        f"{path}: key {k!r} under '{where or '(top)'}' is not a string "
                        f"({type(k).__name__}); quote it"
                    )
                total += size(v, f"{where}.{k}" if where else k)
        elif isinstance(node, list):
            total += sum(size(v, f"{where}[{i}]") for i, v in enumerate(node))
        sizes[key] = total
        if total > MAX_EXPANDED_NODES:
            raise RecipeError(
                f"{path}: the recipe expands to more than {MAX_EXPANDED_NODES:,} values through "
                "YAML aliases (&anchor / *alias); write the repeated parts out or use compose"
            )
        return total

    size(data, "")
