"""Check a recipe without training: keys, types, paths and class names.

:func:`check_recipe` runs, in order:

1. the fast key pass of :func:`blindkit.recipe.validate_recipe` (misspelt keys, unknown
   components, with "did you mean");
2. the types, through the same LightningCLI parser as ``blindkit fit``
   (:class:`~blindkit.engine.RecipeCLI`, its components built on the meta device). A fragment without a ``model`` or ``data`` (``trainer/cpu``) has each of its
   sections parsed on its own;
3. the values (:func:`blindkit.recipe_values.check_values`: finiteness and ranges of every
   number that reaches the optimiser, trainer, objective or data, seeds), then the paths that
   must exist: init arguments named in :data:`PATH_ARGS` (relative paths are
   taken from the working directory, as ``blindkit fit`` would) and ``ckpt_path``;
4. every source's own sample check (:meth:`blindkit.data.Source.check`: a mask folder opens
   :data:`SAMPLE_FILES` masks for their names, encodings and sizes), then the class set against
   the categories each source lists (:meth:`blindkit.data.Source.list_categories`: a COCO
   annotation file's ``categories``, a mask folder's file names, a plugin's own list), with the
   list of categories in the error. Sources that list none are checked at setup. A mask
   folder whose sampled masks are all zero is refused, and so is a ``background_sources``
   name that names no source.

Every problem is a :class:`~blindkit.recipe.RecipeError` with one line naming the recipe and
the dotted key.

Example:
    >>> from blindkit.recipe_check import check_recipe
    >>> check_recipe(["experiments/tiny_blind"])  # notes: what could not be checked
    []
"""

from __future__ import annotations

import contextlib
import copy
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
from lightning.pytorch.cli import LightningArgumentParser

from blindkit.engine import EngineError, Loaded, RecipeCLI, load
from blindkit.error_lines import build_error, parser_line, shown_value
from blindkit.files import os_reason
from blindkit.recipe import RecipeError, _resolve_class
from blindkit.recipe_values import ValueRefused, check_values

__all__ = ["PATH_ARGS", "SAMPLE_FILES", "check_recipe"]

#: How many files of each source ``recipe validate`` opens (:meth:`Source.check`).
SAMPLE_FILES = 16

#: Init arguments that name inputs which must exist: ``"file"`` or ``"dir"``. A string given
#: to ``encoder`` is a checkpoint path (a module given as ``class_path`` is not checked).
PATH_ARGS: dict[str, str] = {
    "annotation_file": "file",
    "image_dir": "dir",
    "mask_dir": "dir",
    "root": "dir",
    "keys_file": "file",
    "weights": "file",
    "encoder": "file",
}

#: Keys of ``blindkit fit`` that are not parser arguments of a stage-less ``RecipeCLI``.
_SUBCOMMAND_KEYS = ("ckpt_path", "return_predictions")


def _one_line(message: str) -> str:
    # The config reaches the parser as one object; the key is named after the colon.
    return parser_line(message).removeprefix('Parser key "config": ')


class _CheckParser(LightningArgumentParser):
    """The engine's parser, raising :class:`RecipeError` (one line) instead of exiting."""

    def error(self, message: str, ex: Exception | None = None) -> Any:
        raise RecipeError(_one_line(message))


class _ParseOnly(RecipeCLI):
    def instantiate_classes(self) -> None:
        """Build the components on the meta device.

        Constructors check their arguments (sizes, ranges) as ``fit`` would, without memory
        for weights.
        """
        import torch

        try:
            with torch.device("meta"):
                self.parser.instantiate_classes(self.config)
        except Exception as exc:
            raise RecipeError(build_error(exc)) from None

    def after_instantiate_classes(self) -> None:
        """Nothing was built for real: no checkpoint callback to set up."""


def _parse_with_cli(config: Mapping[str, Any], source: str) -> None:
    """Parse (and build on the meta device) through the engine's LightningCLI, as ``fit`` does."""
    # The caller names the recipe in parser errors; value checks name it themselves.
    loaded = Loaded([dict(config)], {}, dict(config), "", (source,))
    try:
        _ParseOnly(loaded, None, save_config_callback=None, seed_everything_default=False)
    except EngineError as exc:
        raise RecipeError(str(exc)) from None


def _parse_sections(config: Mapping[str, Any]) -> None:
    parser = _CheckParser(exit_on_error=False)
    if "trainer" in config:
        parser.add_lightning_class_args(pl.Trainer, "trainer")
    if "model" in config:
        parser.add_subclass_arguments(pl.LightningModule, "model", fail_untyped=False)
    if "data" in config:
        parser.add_subclass_arguments(pl.LightningDataModule, "data", fail_untyped=False)
    sections = {k: v for k, v in config.items() if k not in _SUBCOMMAND_KEYS}
    if not sections:
        return
    try:
        parser.parse_object(sections)
    except RecipeError:
        raise
    except Exception as exc:  # jsonargparse raises several types; give one line
        raise RecipeError(_one_line(str(exc))) from None


def _nodes(node: Any, where: str) -> Iterator[tuple[str, Mapping[str, Any]]]:
    """Every ``{class_path, init_args}`` node under ``node``, with its dotted key."""
    if isinstance(node, Mapping):
        if "class_path" in node:
            yield where, node
        for k, v in node.items():
            yield from _nodes(v, f"{where}.{k}" if where else str(k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _nodes(v, f"{where}[{i}]")


def _check_path(value: Any, kind: str, where: str, source: str) -> None:
    if not isinstance(value, (str, os.PathLike)):
        return
    p = Path(value).expanduser()
    try:
        ok = p.is_file() if kind == "file" else p.is_dir()
        found = " but is a folder" if kind == "file" and p.is_dir() else ""
        found = found or (" but is a file" if kind == "dir" and p.is_file() else "")
    except (OSError, ValueError) as exc:  # too long a name, a NUL byte...
        ok, found = False, f" ({os_reason(exc)})"
    if not ok:
        what = "file" if kind == "file" else "folder"
        base = "" if p.is_absolute() else f" (relative to {Path.cwd()})"
        shown_path = shown_value(os.fsdecode(value))
        raise RecipeError(f"{source}: {where}: {what} {shown_path} does not exist{base}{found}")


def _check_paths(config: Mapping[str, Any], source: str) -> None:
    ckpt = config.get("ckpt_path")
    if ckpt:
        _check_path(ckpt, "file", "ckpt_path", source)
    for where, node in _nodes(config, ""):
        init_args = node.get("init_args") or {}
        if not isinstance(init_args, Mapping):
            continue
        for key, kind in PATH_ARGS.items():
            if init_args.get(key) is not None:
                _check_path(init_args[key], kind, f"{where}.init_args.{key}", source)


def _instantiate(value: Any, where: str, source: str) -> Any:
    """Nested ``{class_path, init_args}`` nodes built, depth first (lists too)."""
    if isinstance(value, Mapping) and "class_path" in value:
        return _build(value, where, source)
    if isinstance(value, list):
        return [_instantiate(v, f"{where}[{i}]", source) for i, v in enumerate(value)]
    return value


def _build(node: Mapping[str, Any], where: str, source: str) -> Any:
    cls = _resolve_class(str(node["class_path"]), where, source)
    init_args = dict(node.get("init_args") or {})
    kwargs = {k: _instantiate(v, f"{where}.init_args.{k}", source) for k, v in init_args.items()}
    try:
        return cls(**kwargs)
    except Exception as exc:
        raise RecipeError(f"{source}: {where}: {type(exc).__name__}: {exc}") from None


def _source_categories(src: Any, ann_where: str, source: str) -> tuple[list[str], str] | None:
    """A built source's class names and their listing for messages; ``None`` if it lists none.

    Uses :meth:`blindkit.data.Source.list_categories`; a COCO file's listing carries the ids.
    """
    from blindkit.data.coco import CocoInstances, load_coco_json
    from blindkit.data.errors import DataError

    try:
        if isinstance(src, CocoInstances):  # its categories are in the annotation file
            data = load_coco_json(src.annotation_file)
            cats = {
                int(c["id"]): str(c["name"])
                for c in data["categories"]
                if isinstance(c, dict) and "id" in c and "name" in c
            }
            listing = ", ".join(f"{n} ({k})" for k, n in sorted(cats.items()))
            return list(cats.values()), f"{src.annotation_file}: {listing}"
        names = src.list_categories()
    except DataError as exc:
        raise RecipeError(f"{source}: {ann_where}: {exc}") from None
    return None if names is None else (list(names), f"{src.name}: {', '.join(names)}")


def _check_masks_mark_something(src: Any, where: str, source: str) -> None:
    """Refuse a mask folder whose sampled masks are all zero (no object in any of them).

    Opens the first :data:`SAMPLE_FILES` mask PNGs with the public reader
    (:func:`blindkit.data.masks.read_mask_labels`); a few empty masks are allowed.
    """
    from blindkit.data.errors import DataError
    from blindkit.data.folders import MaskFolder, list_images
    from blindkit.data.masks import read_mask_labels
    from blindkit.files import shown

    if not isinstance(src, MaskFolder):
        return
    try:
        files = list_images(src.mask_dir, recursive=True, suffixes=(".png",))[:SAMPLE_FILES]
        if not files or any(int(read_mask_labels(f, src.encoding).max()) > 0 for f in files):
            return
    except DataError:  # a broken mask is the source check's to name (or setup's)
        return
    raise RecipeError(
        f"{source}: {where}: the {len(files)} masks opened ({shown(files[0])}"
        f"{', ...' if len(files) > 1 else ''}) are all zero: they mark no object; "
        "a mask marks its object with non-zero pixels"
    )


def _check_class_names(config: Mapping[str, Any], source: str) -> None:
    from blindkit.data.class_sets import ClassSet
    from blindkit.data.errors import ClassSetError
    from blindkit.data.folders import ImageFolder
    from blindkit.data.source import Source

    for where, node in _nodes(config, ""):
        init_args = node.get("init_args") or {}
        if not isinstance(init_args, Mapping):
            continue
        sources, cs_node = init_args.get("sources"), init_args.get("class_set")
        if not isinstance(sources, list) or not isinstance(cs_node, Mapping):
            continue
        if "class_path" not in cs_node:
            continue
        class_set = _build(cs_node, f"{where}.init_args.class_set", source)
        if not isinstance(class_set, ClassSet):
            continue
        found: list[str] = []
        listings: list[str] = []
        unchecked = False
        src_names: dict[str, int] = {}
        unbuilt = False
        for i, src_node in enumerate(sources):
            if not isinstance(src_node, Mapping) or "class_path" not in src_node:
                continue
            key = f"{where}.init_args.sources[{i}]"
            try:
                src = _build(src_node, key, source)
            except RecipeError:  # types were parsed above; what cannot be built here is left
                unchecked = unbuilt = True  # to setup (e.g. a plugin argument needing its runtime)
                continue
            if not isinstance(src, Source):
                continue
            src_names[src.name] = i  # unique: the datamodule's constructor refused duplicates
            problems = src.check(class_set, sample=SAMPLE_FILES)
            if problems:
                more = f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else ""
                raise RecipeError(f"{source}: {key}: {problems[0]}{more}")
            _check_masks_mark_something(src, f"{key}.init_args.mask_dir", source)
            if isinstance(src, ImageFolder):  # backgrounds only: no classes
                continue
            listed = _source_categories(src, f"{key}.init_args", source)
            if listed is None:
                unchecked = True
                continue
            cats, listing = listed
            listings.append(listing)
            with contextlib.suppress(ClassSetError):  # no class of the set in this source
                found += list(
                    class_set.resolve(dict(enumerate(cats)), source=src.name, strict=False).values()
                )
        wanted = init_args.get("background_sources")
        if isinstance(wanted, list) and not unbuilt:
            for j, name in enumerate(wanted):
                if name not in src_names:
                    raise RecipeError(
                        f"{source}: {where}.init_args.background_sources[{j}]: no source is "
                        f"named {shown_value(name)}; the sources are {', '.join(sorted(src_names))}"
                    )
        if not listings or unchecked:
            continue  # a class may live in a source whose classes are only known at setup
        missing = class_set.missing(found)
        if missing or not found:
            names = ", ".join(map(repr, missing or class_set.names))
            raise RecipeError(
                f"{source}: {where}.init_args.class_set: class set {class_set.name!r}: {names} "
                f"is not a category of the sources; categories of {'; '.join(listings)}"
            )


def check_recipe(recipes: Sequence[str | Path]) -> list[str]:
    """Check recipes merged in order (as ``--config A --config B``), without training.

    Args:
        recipes: recipe files or shipped recipe names.

    Returns:
        notes: what could not be checked (keys given to a ``**kwargs`` constructor).

    Raises:
        RecipeError: the first problem, one line naming the recipe and the key.
    """
    source = " + ".join(str(r) for r in recipes)
    notes: list[str] = []
    loaded = load(recipes, notes=notes)
    merged = loaded.merged
    check_values(merged, loaded.origins())
    seed = merged.get("seed_everything")
    if seed is not None and not isinstance(seed, (bool, int)):
        raise RecipeError(
            f"{source}: seed_everything: expected an int or a bool, got {shown_value(seed)}"
        )
    # Parsed on a copy (jsonargparse edits what it parses); no seeding as a side effect.
    skip = (*_SUBCOMMAND_KEYS, "seed_everything")
    parseable = copy.deepcopy({k: v for k, v in merged.items() if k not in skip})
    try:
        if "model" in merged and "data" in merged:
            _parse_with_cli(parseable, source)
        else:
            _parse_sections(parseable)
    except ValueRefused:
        raise
    except RecipeError as exc:
        raise RecipeError(f"{source}: {exc}") from None
    _check_paths(merged, source)
    _check_class_names(merged, source)
    return notes
