"""What a refused checkpoint holds, and where, found without running any of it.

``torch.load(weights_only=True)`` refuses a file that holds anything but tensors and plain
data, and explains at length how to load it unsafely. blindkit never passes that advice on:
:func:`refusal_reason` says what was refused and where (``the checkpoint holds a callable
(builtins.exec) in callbacks.x``). The key is found by reading the file's pickle with
:class:`_Scanner`, an unpickler that turns every global into an inert record, so no import
happens and nothing of the file runs.

Example:
    >>> import io, pickle, tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "x.ckpt"
    >>> _ = p.write_bytes(pickle.dumps({"callbacks": [print]}))
    >>> callable_at(p, None)
    ('builtins.print', 'callbacks[0]')
"""

from __future__ import annotations

import _compat_pickle
import io
import pickle
import re
import zipfile
from pathlib import Path
from typing import Any

__all__ = ["callable_at", "refusal_reason"]

#: Why a file is refused, said without torch's advice to load it unsafely.
_SAFE = "blindkit loads only tensors and plain data (torch.load weights_only=True)"
_GLOBAL = re.compile(r"GLOBAL ([A-Za-z_][\w.]*)")
#: Sentences of torch's error that advise turning the safe loader off (never shown).
_UNSAFE_ADVICE = ("weights_only", "likely succeed", "safe_globals", "trust", "file an issue")
_MAX_PICKLE = 64 * 2**20  # bytes of ``data.pkl`` scanned to say where a callable is
_MAX_NODES = 100_000


class _Stub:
    """What :class:`_Scanner` makes of any global: an inert record, nothing imported or run."""

    name = ""

    parts: list[Any]

    def __new__(cls, *args: Any, **kwargs: Any) -> _Stub:
        self = object.__new__(cls)
        self.parts = list(args)  # NEWOBJ calls only __new__
        return self

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __setstate__(self, state: Any) -> None:
        self.parts.append(state)

    def __setitem__(self, key: Any, value: Any) -> None:
        self.parts.append({key: value})

    def append(self, value: Any) -> None:
        self.parts.append(value)

    def extend(self, values: Any) -> None:
        self.parts.extend(values)


class _Scanner(pickle.Unpickler):
    """Reads a pickle with every global replaced by a fresh :class:`_Stub` class."""

    def find_class(self, module: str, name: str) -> Any:
        module, name = _compat_pickle.NAME_MAPPING.get((module, name), (module, name))
        module = _compat_pickle.IMPORT_MAPPING.get(module, module)  # __builtin__: builtins
        return type("_Stub", (_Stub,), {"name": f"{module}.{name}"})

    def persistent_load(self, pid: Any) -> None:
        return None


def _pickle_of(path: Path) -> bytes:
    """The pickle of a ``torch.save`` zip (``*/data.pkl``), or the file itself."""
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as archive:
            names = [n for n in archive.namelist() if n.endswith("data.pkl")]
            if not names or archive.getinfo(names[0]).file_size > _MAX_PICKLE:
                return b""
            return archive.read(names[0])
    return path.read_bytes()[:_MAX_PICKLE] if path.stat().st_size <= _MAX_PICKLE else b""


def _stub_name(node: Any) -> str | None:
    if isinstance(node, _Stub):
        return node.name
    if isinstance(node, type) and issubclass(node, _Stub):
        return node.name
    return None


def callable_at(path: Path, name: str | None) -> tuple[str, str] | None:
    """``(global, where)`` of the global ``name`` (or the first one torch does not allow).

    The pickle is read by :class:`_Scanner`, which never resolves a global, so nothing of
    the file runs; ``None`` when it cannot be read that way.
    """
    try:
        data = _pickle_of(path)
        root = _Scanner(io.BytesIO(data)).load() if data else None
    except Exception:
        return None
    todo: list[tuple[Any, str, int]] = [(root, "", 0)]
    seen = 0
    while todo and seen < _MAX_NODES:
        node, where, depth = todo.pop()
        seen += 1
        found = _stub_name(node)
        if found is not None and (
            (name is None and not found.startswith(("torch.", "collections.OrderedDict")))
            or (name is not None and found.rsplit(".")[-1] == name.rsplit(".")[-1])
        ):
            return found, where or "its data"
        if depth > 64:
            continue
        children: list[tuple[Any, str]] = []
        if isinstance(node, dict):
            children = [(v, f"{where}.{k}" if where else str(k)) for k, v in node.items()]
        elif isinstance(node, list | tuple):
            children = [(v, f"{where}[{i}]") for i, v in enumerate(node)]
        elif isinstance(node, _Stub):
            children = [(v, where) for v in node.parts]
        todo += [(v, w, depth + 1) for v, w in reversed(children)]
    return None


def _advice_free(text: str) -> str:
    """``text`` without the sentences that advise loading the file unsafely."""
    sentences = re.split(r"(?<=[.:])\s+", " ".join(text.split()))
    kept = [s for s in sentences if not any(a in s for a in _UNSAFE_ADVICE)]
    return " ".join(kept).strip()


def _torch_detail(text: str) -> str:
    """The line of a ``torch.load`` error that says what it stopped at, advice removed."""
    for line in text.splitlines()[1:]:
        line = line.partition("WeightsUnpickler error:")[2] or line
        line = _advice_free(line)
        if line and not line.startswith("Check the documentation"):
            return line
    return ""


def refusal_reason(exc: BaseException, path: Path) -> str:
    """What ``torch.load(weights_only=True)`` refused in ``path``, and why, in one line.

    torch explains at length how to load the file unsafely; blindkit never suggests that.
    A refused global is named with the key that holds it (``callbacks.x``), found by
    :func:`callable_at` without running anything.
    """
    text = str(exc)
    is_zip = zipfile.is_zipfile(path)
    if "Weights only load failed" in text or isinstance(exc, pickle.UnpicklingError):
        match = _GLOBAL.search(text)
        name = match.group(1) if match else None
        at = callable_at(path, name) or ((name, "its data") if name else None)
        if at is not None:
            full = at[0] if "." in at[0] else f"builtins.{at[0]}"
            return f"refused by the safe loader: the checkpoint holds a callable ({full}) in {at[1]}; {_SAFE}"
        detail = _torch_detail(text)
        what = "data the safe loader does not read" if is_zip else "not a torch.save file"
        return (
            f"refused by the safe loader: {what}"
            + (f" ({detail})" if detail else "")
            + f"; {_SAFE}"
        )
    lines = [_advice_free(ln) for ln in text.splitlines() if _advice_free(ln)]
    lines = [_first_sentence(lines[0])] if lines else []
    if isinstance(exc, KeyError | EOFError) or not is_zip:
        return "not a checkpoint written by torch.save" + (
            f" ({type(exc).__name__}: {lines[0]})" if lines else " (the file is empty or cut)"
        )
    return f"{type(exc).__name__}: {lines[0]}" if lines else type(exc).__name__


def _first_sentence(text: str) -> str:
    """The first sentence of a library's message (torch explains a corrupt zip at length)."""
    return re.split(r"(?<=[.!?])\s+", text.strip(), maxsplit=1)[0].rstrip(".")
