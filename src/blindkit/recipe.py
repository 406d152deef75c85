"""Recipes: YAML files for the ``blindkit`` CLI, with a version key and short names.

A recipe is a LightningCLI config (``trainer``, ``model``, ``data``, ...) plus a
``blindkit_recipe: 1`` version key. ``class_path`` may be a registry short name
(``class_path: blind``) or a full import path. Recipes shipped with the package are
addressable by name (``--config quickstart``); see :func:`list_recipes`.

A recipe may list other recipes under ``compose:`` (names of shipped recipes, or paths
relative to the recipe's own folder); they are merged in order, then the recipe itself on
top, exactly as ``--config A --config B --config recipe`` would (later ones win)::

    blindkit_recipe: 1
    compose: [model/blind_cpu, data/coco_person, trainer/cpu]
    model:
      init_args: {omega: 2.0}

YAML is read only with ``yaml.SafeLoader`` (a key given twice in one mapping is refused).
"""

from __future__ import annotations

import difflib
import importlib
import inspect
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from blindkit.error_lines import shown_value
from blindkit.recipe_yaml import RecipeError, check_structure, read_recipe_yaml
from blindkit.registry import REGISTRY
from blindkit.trust import import_refusal, looks_importable

__all__ = [
    "RECIPE_VERSION",
    "RecipeError",
    "check_imports",
    "find_recipe",
    "list_recipes",
    "load_recipe",
    "resolve_short_names",
    "validate_recipe",
]

RECIPE_VERSION = 1
VERSION_KEY = "blindkit_recipe"
COMPOSE_KEY = "compose"
TOP_LEVEL_KEYS = (
    "seed_everything",
    "trainer",
    "model",
    "data",
    "ckpt_path",
    "optimizer",
    "lr_scheduler",
    "return_predictions",
)


def _recipe_root() -> Any:
    return resources.files("blindkit.recipes")


def list_recipes() -> list[str]:
    """Names of the recipes shipped inside the package (``experiments/coco_person_blind``...)."""
    root = _recipe_root()
    out: list[str] = []

    def walk(node: Any, prefix: str) -> None:
        for child in node.iterdir():
            if child.is_dir() and not child.name.startswith("_"):
                walk(child, f"{prefix}{child.name}/")
            elif child.name.endswith(".yaml"):
                out.append(prefix + child.name[: -len(".yaml")])

    walk(root, "")
    return sorted(out)


def _is_file(path: Any) -> bool:
    """``path.is_file()``; a name the OS refuses (too long, a NUL byte) is no file."""
    try:
        return bool(path.is_file())
    except (OSError, ValueError):
        return False


def find_recipe(name_or_path: str | Path) -> Path:
    """A file path, or the shipped recipe of that name (with or without ``.yaml``).

    Raises:
        RecipeError: neither a file nor a shipped recipe; lists close names.
    """
    p = Path(name_or_path).expanduser()
    if _is_file(p):
        return p
    name = str(name_or_path).removesuffix(".yaml")
    candidate = _recipe_root().joinpath(*f"{name}.yaml".split("/"))
    if _is_file(candidate):
        return Path(str(candidate))
    names = list_recipes()
    by_base = [n for n in names if n.rsplit("/", 1)[-1] == name]
    if len(by_base) == 1:
        return find_recipe(by_base[0])
    bases = {n.rsplit("/", 1)[-1]: n for n in names}
    close = difflib.get_close_matches(name, names, n=3) or [
        bases[b] for b in difflib.get_close_matches(name, list(bases), n=3)
    ]
    shipped = f"; shipped: {', '.join(names)}"
    if len(shipped) > 160:  # the whole list would make a long line
        shipped = f"; {len(names)} recipes are shipped (blindkit recipe list)"
    hint = f"; did you mean {', '.join(close)}?" if close else shipped
    raise RecipeError(
        f"no recipe file or shipped recipe named {shown_value(str(name_or_path))}{hint}"
    )


def load_recipe(name_or_path: str | Path, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Read a recipe with ``yaml.safe_load``, check its version, resolve short names.

    The recipes it names under ``compose:`` are loaded first and merged in order, with the
    recipe itself on top.

    Returns:
        The config dict without the version and ``compose`` keys.

    Raises:
        RecipeError: one line naming the file and the key; also for an import path that
            :mod:`blindkit.trust` does not allow.
    """
    path = find_recipe(name_or_path)
    data = read_recipe_yaml(path)
    if data is None:
        raise RecipeError(f"{path}: the recipe is empty (it needs at least '{VERSION_KEY}: 1')")
    if not isinstance(data, dict):
        raise RecipeError(f"{path}: a recipe must be a mapping, got {type(data).__name__}")
    check_structure(data, path)
    version = data.pop(VERSION_KEY, RECIPE_VERSION)
    if type(version) is not int or version != RECIPE_VERSION:  # True == 1 in Python
        raise RecipeError(
            f"{path}: {VERSION_KEY}: {shown_value(version)} is not supported; this blindkit reads version "
            f"{RECIPE_VERSION}"
        )
    parts = data.pop(COMPOSE_KEY, None)
    check_imports(data, str(path))  # every reader of recipes: nothing unallowed is imported
    if parts is None:
        return resolve_short_names(data)
    if isinstance(parts, str):
        parts = [parts]
    if not isinstance(parts, list) or not all(isinstance(p, str) for p in parts):
        raise RecipeError(f"{path}: {COMPOSE_KEY}: must be a list of recipe names or paths")
    chain = (*_chain, path.resolve())
    base: dict[str, Any] = {}
    for part in parts:
        local = path.parent / part
        local_yaml = path.parent / f"{part}.yaml"
        target = local if _is_file(local) else local_yaml if _is_file(local_yaml) else None
        try:
            found = target or find_recipe(part)
        except RecipeError as exc:
            raise RecipeError(f"{path}: {COMPOSE_KEY}: {exc}") from None
        if found.resolve() in chain:
            cycle = " -> ".join(str(p) for p in (*chain, found.resolve()))
            raise RecipeError(f"{path}: {COMPOSE_KEY}: recipes include each other: {cycle}")
        base = merge(base, load_recipe(found, chain))
    return merge(base, resolve_short_names(data))


def resolve_short_names(node: Any, _done: dict[int, Any] | None = None) -> Any:
    """Replace every ``class_path: <registry name>`` by the component's import path.

    A node shared through a YAML alias is resolved once and stays shared, so a recipe of
    nested aliases is not expanded.
    """
    done = {} if _done is None else _done
    if not isinstance(node, (dict, list)):
        return node
    if id(node) in done:
        return done[id(node)]
    if isinstance(node, dict):
        out: dict[str, Any] = {}
        done[id(node)] = out
        for k, v in node.items():
            if k == "class_path" and isinstance(v, str):
                out[k] = REGISTRY.resolve_class_path(v)
            else:
                out[k] = resolve_short_names(v, done)
        return out
    items: list[Any] = []
    done[id(node)] = items
    items.extend(resolve_short_names(v, done) for v in node)
    return items


def _import(path: str) -> Any:
    module, _, name = path.rpartition(".")
    if not module:
        raise ImportError(path)
    obj: Any = importlib.import_module(module)
    return getattr(obj, name)


def _resolve_class(class_path: str, where: str, source: str) -> Any:
    path = REGISTRY.resolve_class_path(class_path)
    refusal = import_refusal(path)
    if refusal is not None:  # before anything is imported
        raise RecipeError(f"{source}: {where}.class_path: {refusal}")
    try:
        return _import(path)
    except (ImportError, AttributeError):
        pass
    # LightningCLI also accepts a bare class name of an imported subclass.
    for entry in REGISTRY.list():
        if entry.obj.__name__ == class_path:
            return entry.obj
    names = sorted({e.name for e in REGISTRY.list()} | {e.obj.__name__ for e in REGISTRY.list()})
    close = difflib.get_close_matches(class_path, names, n=3)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    raise RecipeError(
        f"{source}: {where}.class_path: cannot import {shown_value(class_path)}{hint}"
    )


def _check_keys(keys: list[str], valid: list[str], where: str, source: str, owner: str) -> None:
    for key in keys:
        if key not in valid:
            close = difflib.get_close_matches(key, valid, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise RecipeError(
                f"{source}: unknown key '{where}.{key}' for {owner}{hint}; valid keys: "
                f"{', '.join(valid)}"
            )


def _params(cls: Any) -> tuple[list[str], bool]:
    sig = inspect.signature(cls)
    names = [
        p.name for p in sig.parameters.values() if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
    ]
    has_kwargs = any(p.kind == p.VAR_KEYWORD for p in sig.parameters.values())
    return names, has_kwargs


def _validate_class_node(
    node: Mapping[str, Any], where: str, source: str, notes: list[str] | None = None
) -> None:
    extra = [k for k in node if k not in ("class_path", "init_args", "dict_kwargs")]
    if extra:
        _check_keys(extra, ["class_path", "init_args", "dict_kwargs"], where, source, "a component")
    cls = _resolve_class(str(node["class_path"]), where, source)
    init_args = node.get("init_args") or {}
    if not isinstance(init_args, dict):
        raise RecipeError(f"{source}: {where}.init_args must be a mapping")
    names, has_kwargs = _params(cls)
    free = node.get("dict_kwargs") or {}
    unknown = [k for k in (free if isinstance(free, dict) else {}) if k not in names]
    if has_kwargs and unknown and notes is not None:
        notes.append(
            f"{source}: {where}.dict_kwargs: {cls.__module__}.{cls.__qualname__} takes "
            f"**kwargs, so {', '.join(map(repr, unknown))} cannot be checked here (a misspelling "
            "would only show when it is built)"
        )
    if not has_kwargs:
        _check_keys(
            list(init_args),
            names,
            f"{where}.init_args",
            source,
            f"{cls.__module__}.{cls.__qualname__}",
        )
    for k, v in init_args.items():
        _validate_value(v, f"{where}.init_args.{k}", source, notes)


def _validate_value(v: Any, where: str, source: str, notes: list[str] | None = None) -> None:
    if isinstance(v, dict) and "class_path" in v:
        _validate_class_node(v, where, source, notes)
    elif isinstance(v, list):
        for i, item in enumerate(v):
            _validate_value(item, f"{where}[{i}]", source, notes)


def validate_recipe(
    config: Mapping[str, Any], source: str = "recipe", notes: list[str] | None = None
) -> None:
    """Check keys and class paths of a (merged) recipe against the constructors' signatures.

    This is the fast first pass behind the CLI's one-line errors; LightningCLI then checks
    the types.

    Args:
        config: the recipe.
        source: its name, for messages.
        notes: when given, receives one line per component whose constructor takes
            ``**kwargs`` and is given ``dict_kwargs`` keys its signature does not name (they
            cannot be checked before it is built).

    Raises:
        RecipeError: one line naming the source, the dotted key and the valid keys.
    """
    import lightning.pytorch as pl

    check_imports(config, source)
    _check_keys(list(config), [*TOP_LEVEL_KEYS], "", source, "a recipe")
    trainer = config.get("trainer") or {}
    if isinstance(trainer, dict):
        names, _ = _params(pl.Trainer)
        _check_keys(list(trainer), names, "trainer", source, "lightning.pytorch.Trainer")
        for k, v in trainer.items():
            _validate_value(v, f"trainer.{k}", source)
    for key in ("model", "data", "optimizer", "lr_scheduler"):
        node = config.get(key)
        if isinstance(node, dict) and "class_path" in node:
            _validate_class_node(node, key, source, notes)
        elif isinstance(node, dict) and key in ("model", "data"):
            raise RecipeError(
                f"{source}: '{key}' needs a class_path (a registry short name or an import path)"
            )


def check_imports(node: Any, source: str, where: str = "", _seen: set[int] | None = None) -> None:
    """Refuse, before any import, a ``class_path`` or import-path value the user did not allow.

    See :mod:`blindkit.trust`: registered components, ``blindkit``, ``torch``, ``lightning``
    and plugin packages pass; anything else needs ``--plugins`` or ``--allow-import``.

    Raises:
        RecipeError: names the key and the module.
    """
    seen = set() if _seen is None else _seen
    if id(node) in seen:  # a node shared through YAML aliases: checked once
        return
    seen.add(id(node))
    if isinstance(node, Mapping):
        for k, v in node.items():
            key = f"{where}.{k}" if where else str(k)
            if isinstance(v, str) and (k == "class_path" or looks_importable(v)):
                refusal = import_refusal(REGISTRY.resolve_class_path(v))
                if refusal is not None:
                    raise RecipeError(f"{source}: {key}: {refusal}")
            else:
                check_imports(v, source, key, seen)
    elif isinstance(node, list):
        for i, v in enumerate(node):
            if isinstance(v, str) and looks_importable(v):
                refusal = import_refusal(v)
                if refusal is not None:
                    raise RecipeError(f"{source}: {where}[{i}]: {refusal}")
            else:
                check_imports(v, source, f"{where}[{i}]", seen)


def merge(a: dict[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    """Deep-merge ``b`` into a copy of ``a`` (later ``--config`` files win, as in LightningCLI).

    Changing ``class_path`` of a node drops the earlier ``init_args`` of that node.
    """
    out = dict(a)
    for k, v in b.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            if "class_path" in v and v.get("class_path") != out[k].get("class_path"):
                out[k] = dict(v)
            else:
                out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out
