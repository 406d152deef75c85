"""Named experiment presets read from the YAML files shipped in ``blindkit/experiments/presets/``.

Each file maps a preset's name to its settings, one ``key: value`` a line (so a change of size
reads as a one-line diff); :func:`load_presets` checks every key and type against the preset's
dataclass and raises :class:`PresetError` naming the file, the preset and the key.

Example:
    >>> from blindkit.experiments.quickstart import PRESETS
    >>> PRESETS["tiny"].size
    32
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import yaml

from blindkit.errors import BlindkitError

__all__ = ["PRESETS_DIR", "PresetError", "load_presets"]

#: The folder of the shipped preset files.
PRESETS_DIR = Path(__file__).with_name("presets")

T = TypeVar("T")


class PresetError(BlindkitError, ValueError):
    """A preset file is unreadable or a preset's key or value does not fit its dataclass."""


def _convert(value: Any, hint: Any, where: str) -> Any:
    """``value`` as the annotation ``hint`` wants it (YAML lists as tuples, ints as floats)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1:
            return _convert(value, inner[0], where)
    elif origin is tuple:
        if isinstance(value, list) and len(value) == len(args):
            return tuple(_convert(v, a, where) for v, a in zip(value, args, strict=True))
    elif hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif hint in (int, str, bool):
        if isinstance(value, hint) and (hint is bool or not isinstance(value, bool)):
            return value
    else:  # pragma: no cover - a preset dataclass with a field type this reader lacks
        raise TypeError(f"{where}: unsupported preset field type {hint!r}")
    raise PresetError(f"{where}: expected {hint!r}, got {value!r}")


def load_presets(cls: type[T], filename: str, folder: Path = PRESETS_DIR) -> dict[str, T]:
    """The presets of ``folder/filename``, each built as ``cls(name=<its key>, **settings)``.

    Args:
        cls: the preset dataclass; it has a ``name`` field, which the file's keys fill.
        filename: the YAML file inside ``folder``.
        folder: where the file is (the shipped presets by default).

    Returns:
        The presets by name, in the file's order.

    Raises:
        PresetError: unreadable YAML, an unknown or missing key, or a value of the wrong type;
            the message names the file, the preset and the key.
    """
    path = folder / filename
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise PresetError(f"{path}: cannot read presets: {e}".splitlines()[0]) from e
    if not isinstance(doc, dict) or not doc:
        raise PresetError(f"{path}: expected a mapping of preset names to settings")
    make: Callable[..., T] = cls
    if not dataclasses.is_dataclass(cls):  # pragma: no cover - a programming error
        raise TypeError(f"{cls!r} is not a dataclass")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name != "name"}
    hints = typing.get_type_hints(cls)
    out: dict[str, T] = {}
    for name, settings in doc.items():
        if not isinstance(settings, dict):
            raise PresetError(f"{path}: preset {name!r}: expected a mapping of settings")
        unknown = sorted(set(settings) - set(fields))
        if unknown:
            raise PresetError(f"{path}: preset {name!r}: unknown key {unknown[0]!r}")
        missing = [
            k
            for k, f in fields.items()
            if k not in settings
            and f.default is dataclasses.MISSING
            and f.default_factory is dataclasses.MISSING
        ]
        if missing:
            raise PresetError(f"{path}: preset {name!r}: missing key {missing[0]!r}")
        values = {
            k: _convert(v, hints[k], f"{path}: preset {name!r}, key {k!r}")
            for k, v in settings.items()
        }
        out[str(name)] = make(name=str(name), **values)
    return out
