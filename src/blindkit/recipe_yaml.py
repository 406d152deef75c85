"""Recipe files as YAML: the safe loader, its limits, and the error every recipe check raises.

Recipes are read only with :func:`read_recipe_yaml`: a file over :data:`MAX_RECIPE_BYTES` is
refused before it is parsed, then :class:`RecipeLoader`, a ``yaml.SafeLoader``, reads it and

- refuses a key given twice in one mapping and non-hashable keys (merge keys, ``<<: *base``,
  work as YAML 1.1 defines them: the mapping's own keys win over the merged ones);
- refuses nesting deeper than :data:`MAX_DEPTH`, a scalar longer than :data:`MAX_SCALAR`
  characters, and an alias inside the node it names (``callbacks: &cb [*cb]``), each before
  anything recurses into it, with the line it is on.

:func:`check_structure` then refuses non-string keys and "billion laughs" alias bombs
(:data:`MAX_EXPANDED_NODES`) before anything walks the tree. Values in messages are elided
(:func:`blindkit.error_lines.shown_value`), so an error line stays short.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml
from yaml.composer import ComposerError
from yaml.events import AliasEvent, CollectionStartEvent, ScalarEvent

from blindkit.error_lines import elide, shown_value
from blindkit.errors import BlindkitError
from blindkit.files import FileError, read_bytes, shown

__all__ = [
    "MAX_DEPTH",
    "MAX_EXPANDED_NODES",
    "MAX_RECIPE_BYTES",
    "MAX_SCALAR",
    "RecipeError",
    "RecipeLoader",
    "check_structure",
    "read_recipe_yaml",
    "yaml_reason",
]

#: The largest recipe file read (bytes): recipes are a few KiB.
MAX_RECIPE_BYTES = 1 << 20

#: The longest scalar (key or value) of a recipe, in characters.
MAX_SCALAR = 64 * 1024

#: The deepest nesting of mappings and lists: shipped recipes nest 6 levels.
MAX_DEPTH = 100


class RecipeError(BlindkitError, ValueError):
    """A recipe is malformed; the message is one line naming the file and the key."""


class _Limit(ComposerError):
    """A limit of this module was reached (the YAML itself may be valid)."""


def _mark(event: Any) -> Any:
    """Where an event starts (typed loosely: PyYAML has a Python and a C ``Mark``)."""
    return event.start_mark


class RecipeLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping.

    Plain YAML keeps the last value, silently dropping the first.
    """

    _depth = 0
    _open: tuple[str, ...] = ()

    def compose_node(self, parent: Any, index: Any) -> Any:
        """Refuse an alias inside its own anchor, deep nesting and long scalars, then compose."""
        event = self.peek_event()
        if isinstance(event, AliasEvent):
            if event.anchor in self._open:
                raise _Limit(
                    None,
                    None,
                    f"alias *{event.anchor} is inside the node &{event.anchor} names (a recipe "
                    "cannot contain itself)",
                    _mark(event),
                )
            return super().compose_node(parent, index)
        if isinstance(event, ScalarEvent) and len(event.value) > MAX_SCALAR:
            raise _Limit(
                None,
                None,
                f"a value of {len(event.value):,} characters ({shown_value(event.value)}); "
                f"values are at most {MAX_SCALAR:,}",
                _mark(event),
            )
        if not isinstance(event, CollectionStartEvent):
            return super().compose_node(parent, index)
        if self._depth >= MAX_DEPTH:
            raise _Limit(
                None,
                None,
                f"nested more than {MAX_DEPTH} levels deep (mappings and lists)",
                _mark(event),
            )
        saved = self._open
        self._depth += 1
        self._open = (*saved, event.anchor) if event.anchor else saved
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1
            self._open = saved

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, Any] = {}
        own = [(k, v) for k, v in node.value if k.tag != "tag:yaml.org,2002:merge"]
        if len(own) != len(node.value):
            self.flatten_mapping(node)  # YAML 1.1 merge keys; the mapping's own keys win
        for key_node, _ in own:
            key = self.construct_object(key_node, deep=deep)
            try:
                hash(key)
            except TypeError:
                raise yaml.constructor.ConstructorError(
                    None,
                    None,
                    f"key {shown_value(key)} is not a string; quote it",
                    key_node.start_mark,
                ) from None
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None,
                    None,
                    f"key {shown_value(key)} is given twice in one mapping (first on line "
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
        return f"{where}{elide(problem, 200)}"
    text = str(exc).strip()
    return elide(text.splitlines()[0], 200) if text else type(exc).__name__


def read_recipe_yaml(path: Path) -> Any:
    """The YAML content of a recipe file, within the limits of this module.

    Raises:
        RecipeError: one line naming the file (and the line): too large, not UTF-8, not
            valid YAML, too deep, a value too long, an alias inside itself.
    """
    name = shown(path)
    try:
        size = os.stat(path).st_size
    except OSError:
        size = 0  # read_bytes names the reason
    if size > MAX_RECIPE_BYTES:
        raise RecipeError(
            f"{name}: the file is {size:,} bytes; a recipe is at most {MAX_RECIPE_BYTES:,} "
            "(1 MiB) -- is it the right file?"
        )
    try:
        data = read_bytes(path, "recipe")
    except FileError as exc:
        raise RecipeError(str(exc)) from None
    if len(data) > MAX_RECIPE_BYTES:  # grew since stat (a pipe, a growing file)
        raise RecipeError(f"{name}: a recipe is at most {MAX_RECIPE_BYTES:,} bytes (1 MiB)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RecipeError(
            f"{name}: not UTF-8 text (byte {exc.start}: {exc.reason}); save it as UTF-8"
        ) from None
    try:
        return yaml.load(text, Loader=RecipeLoader)
    except _Limit as exc:
        raise RecipeError(f"{name}: {yaml_reason(exc)}") from None
    except yaml.YAMLError as exc:
        raise RecipeError(f"{name}: not valid YAML: {yaml_reason(exc)}") from None
    except RecursionError:  # a structure deeper than the limits foresee
        raise RecipeError(f"{name}: nested too deeply to read") from None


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
                        f"{path}: key {shown_value(k)} under '{where or '(top)'}' is not a string "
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
