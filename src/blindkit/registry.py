"""One typed registry for every pluggable component of blindkit.

Users name components by short names in recipes (``class_path: coco``) or by full import
paths; third-party packages add components through the ``blindkit.plugins`` entry-point
group, or the user names local plugin files/folders explicitly (``--plugins`` or the
``BLINDKIT_PLUGINS`` environment variable). Nothing else is ever imported.

Example:
    >>> from blindkit.data import ClassSet
    >>> from blindkit.registry import register, get
    >>> @register("class_set", "my-cars")
    ... class MyCars(ClassSet): ...
    >>> get("class_set", "my-cars") is MyCars
    True
    >>> REGISTRY.unregister("class_set", "my-cars")
"""

from __future__ import annotations

import builtins
import fnmatch
import importlib
import importlib.util
import os
import sys
import traceback
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args

from blindkit.errors import BlindkitError

__all__ = [
    "ENTRY_POINT_GROUP",
    "KINDS",
    "REGISTRY",
    "Entry",
    "Kind",
    "PluginError",
    "Registry",
    "RegistryError",
    "get",
    "list_components",
    "load_plugins",
    "register",
]

Kind = Literal[
    "overlay_source",
    "mask_provider",
    "class_set",
    "downstream_task",
    "datamodule",
    "task",
    "model",
]
KINDS: tuple[str, ...] = get_args(Kind)
ENTRY_POINT_GROUP = "blindkit.plugins"
PLUGIN_PATH_ENV = "BLINDKIT_PLUGINS"

T = TypeVar("T")


class RegistryError(BlindkitError, LookupError):
    """A name is unknown, duplicated, or of an unknown kind."""


class PluginError(BlindkitError, ImportError):
    """A plugin failed to import; the message names the plugin and the cause."""


@dataclass(frozen=True)
class Entry:
    """One registered component.

    Attributes:
        kind: the component's kind (one of :data:`KINDS`).
        name: its short name, unique within the kind.
        obj: the class or factory.
        origin: where it came from: ``blindkit`` for built-ins, ``plugin:<entry point>`` or
            ``path:<file>`` for plugins, else the defining module.
    """

    kind: str
    name: str
    obj: Any
    origin: str

    @property
    def import_path(self) -> str:
        """The ``module.QualName`` that LightningCLI's ``class_path`` accepts."""
        return f"{self.obj.__module__}.{self.obj.__qualname__}"


class Registry:
    """Named components by kind; duplicate names raise (as in mmengine)."""

    def __init__(self) -> None:
        self._entries: dict[tuple[str, str], Entry] = {}
        self._origin_stack: list[str] = []
        self._bases: dict[str, type] = {}

    def declare_base(self, kind: Kind, base: type) -> None:
        """Require every class registered as ``kind`` to subclass ``base``.

        The module that defines a base declares it (``data.source`` declares
        :class:`~blindkit.data.Source` for ``overlay_source`` and ``mask_provider``), so the
        registry needs no import of its own; Lightning's and torch's bases are declared by
        :mod:`blindkit.components`. Factories (functions) are not checked.
        """
        self._check_kind(kind)
        self._bases[kind] = base
        for (k, n), e in self._entries.items():
            if k == kind:
                self._check_base(kind, n, e.obj)

    def _check_base(self, kind: str, name: str, obj: Any) -> None:
        base = self._bases.get(kind)
        if base is not None and isinstance(obj, type) and not issubclass(obj, base):
            raise RegistryError(
                f"{kind} {name!r} ({obj.__module__}.{obj.__qualname__}) must subclass "
                f"{base.__module__}.{base.__qualname__}"
            )

    @staticmethod
    def _check_kind(kind: str) -> None:
        if kind not in KINDS:
            raise RegistryError(f"unknown component kind {kind!r}; kinds are {', '.join(KINDS)}")

    def register(self, kind: Kind, name: str | None = None) -> Callable[[T], T]:
        """Return a decorator that registers a class or factory under ``kind``/``name``.

        Args:
            kind: the component kind.
            name: short name; defaults to the object's ``__name__``.

        Returns:
            The decorator, which returns the object unchanged.

        Raises:
            RegistryError: the kind is unknown, the name is already taken for that kind, or
                a class does not subclass the kind's declared base (:meth:`declare_base`).
        """
        self._check_kind(kind)

        def decorator(obj: T) -> T:
            key_name = name or obj.__name__  # type: ignore[attr-defined]
            key = (kind, key_name)
            if key in self._entries:
                old = self._entries[key]
                if old.obj is obj:
                    return obj  # the same object imported twice, e.g. module reload
                raise RegistryError(
                    f"duplicate {kind} name {key_name!r}: already registered by {old.origin} "
                    f"({old.import_path}); choose another name"
                )
            self._check_base(kind, key_name, obj)  # after the duplicate check: that says more
            origin = self._origin_stack[-1] if self._origin_stack else _origin_of(obj)
            self._entries[key] = Entry(kind, key_name, obj, origin)
            return obj

        return decorator

    def unregister(self, kind: Kind, name: str) -> None:
        """Remove a component (tests and interactive sessions)."""
        self._entries.pop((kind, name), None)

    def get(self, kind: Kind, name: str) -> Any:
        """Look a component up by kind and short name.

        Raises:
            RegistryError: naming the valid names of that kind.
        """
        self._check_kind(kind)
        try:
            return self._entries[(kind, name)].obj
        except KeyError:
            valid = ", ".join(sorted(n for k, n in self._entries if k == kind)) or "(none)"
            raise RegistryError(f"unknown {kind} {name!r}; registered {kind}s: {valid}") from None

    def list(self, kind: str | None = None, filter: str | None = None) -> builtins.list[Entry]:
        """Registered entries, sorted by kind then name.

        Args:
            kind: only this kind.
            filter: a shell-style wildcard on the name (``"coco*"``), as timm's ``list_models``.
        """
        if kind is not None:
            self._check_kind(kind)
        out = [
            e
            for (k, n), e in self._entries.items()
            if (kind is None or k == kind) and (filter is None or fnmatch.fnmatch(n, filter))
        ]
        return sorted(out, key=lambda e: (e.kind, e.name))

    def find(self, name: str) -> builtins.list[Entry]:
        """All entries, of any kind, with this short name."""
        return [e for (_, n), e in self._entries.items() if n == name]

    def resolve_class_path(self, value: str) -> str:
        """Map a short name used as ``class_path`` to its import path; other values pass.

        Raises:
            RegistryError: the short name is registered under several kinds (naming each).
        """
        if "." in value:
            return value
        matches = self.find(value)
        if len(matches) == 1:
            return matches[0].import_path
        if len(matches) > 1:
            found = "; ".join(f"{e.kind} {e.import_path} ({e.origin})" for e in matches)
            raise RegistryError(
                f"short name {value!r} is ambiguous: {found}; write the import path instead"
            )
        return value

    def _push_origin(self, origin: str) -> None:
        self._origin_stack.append(origin)

    def _pop_origin(self) -> None:
        self._origin_stack.pop()


def _origin_of(obj: Any) -> str:
    module = getattr(obj, "__module__", "") or ""
    return "blindkit" if module.split(".")[0] == "blindkit" else module


REGISTRY = Registry()
register = REGISTRY.register
get = REGISTRY.get
list_components = REGISTRY.list


@dataclass(frozen=True)
class PluginLoad:
    """What happened to one plugin: its name, where it came from, and the error if any."""

    name: str
    source: str
    error: str | None = None


_loaded_sources: set[str] = set()


def load_plugins(
    paths: Sequence[str | os.PathLike[str]] = (),
    *,
    entry_point_group: str = ENTRY_POINT_GROUP,
    use_env: bool = True,
    strict: bool = False,
) -> list[PluginLoad]:
    """Import the declared entry points and the plugin paths the user named.

    The built-ins are registered by ``import blindkit`` (:mod:`blindkit.components`), so this
    module imports nothing of blindkit's and is a leaf of the import graph.

    A plugin that fails to import is reported (name and cause) and does not stop the others.

    Args:
        paths: ``.py`` files or package folders the user named (``--plugins``).
        entry_point_group: the entry-point group to read.
        use_env: also read ``os.pathsep``-separated paths from ``BLINDKIT_PLUGINS``.
        strict: raise :class:`PluginError` on the first failure instead of warning.

    Returns:
        One :class:`PluginLoad` per plugin tried.
    """
    results: list[PluginLoad] = []
    for ep in _iter_entry_points(entry_point_group):
        source = f"plugin:{ep.name} ({ep.value})"
        if source in _loaded_sources:
            continue
        results.append(_guarded(ep.name, source, ep.load, strict))
    all_paths: list[str] = [os.fspath(p) for p in paths]
    if use_env and os.environ.get(PLUGIN_PATH_ENV):
        all_paths += [p for p in os.environ[PLUGIN_PATH_ENV].split(os.pathsep) if p]
    for p in all_paths:
        path = Path(p).expanduser().resolve()
        source = f"path:{path}"
        if source in _loaded_sources:
            continue
        results.append(_guarded(path.stem, source, _path_loader(path), strict))
    failures = [r for r in results if r.error]
    if failures and not strict:
        warnings.warn(
            "some blindkit plugins failed to load and were skipped:\n"
            + "\n".join(f"  {r.name} from {r.source}: {r.error}" for r in failures),
            stacklevel=2,
        )
    return results


def _iter_entry_points(group: str) -> Iterable[Any]:
    return entry_points(group=group)


def _guarded(name: str, source: str, load: Callable[[], Any], strict: bool) -> PluginLoad:
    REGISTRY._push_origin(source)
    try:
        obj = load()
        if (
            callable(obj)
            and not isinstance(obj, type)
            and getattr(obj, "__blindkit_setup__", False)
        ):
            obj()
    except BaseException as exc:  # a broken plugin must not hide the others
        if isinstance(exc, KeyboardInterrupt):  # Ctrl-C while importing: stop
            raise
        if isinstance(exc, SystemExit):  # a plugin must not end blindkit without a word
            msg = f"it called sys.exit({exc.code!r}) while being imported"
        else:
            text = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), "")
            msg = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
        if strict:
            raise PluginError(f"plugin {name!r} from {source} failed to import: {msg}") from exc
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {tb[-1].filename}:{tb[-1].lineno})" if tb else ""
        return PluginLoad(name, source, msg + where)
    finally:
        REGISTRY._pop_origin()
    _loaded_sources.add(source)
    return PluginLoad(name, source)


def _path_loader(path: Path) -> Callable[[], Any]:
    return lambda: _import_path(path)


def _import_path(path: Path) -> Any:
    if not path.exists():
        raise FileNotFoundError(f"plugin path {path} does not exist")
    if path.is_dir():
        init = path / "__init__.py"
        if not init.exists():
            raise ImportError(f"plugin folder {path} has no __init__.py")
        mod_name, file = path.name, init
        search = [str(path)]
    else:
        mod_name, file, search = path.stem, path, None
    spec = importlib.util.spec_from_file_location(mod_name, file, submodule_search_locations=search)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot import plugin from {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(mod_name, None)
        raise
    return module
