"""One-line error messages out of long library errors (jsonargparse, torch, OpenCV...).

A library module (no printing): :mod:`blindkit.engine` and :mod:`blindkit.recipe_check` turn
parser and constructor errors into one line with it; :mod:`blindkit.cli.messages` prints them.

:func:`parser_line` turns a jsonargparse error (a ``Parser key "X":`` header, then nested
union errors, subtypes and the given value) into ``MESSAGE (at DOTTED.KEY)``: the innermost
key with its full path (``data.init_args.size``) and, for union-typed keys, the types it
accepts. :func:`first_line` gives the first useful line of any exception, and
:func:`root_cause` the exception at the bottom of a chain.

Example:
    >>> parser_line("Parser key 'size': Expected a <class 'int'>. Got value: big")
    "expected int, got 'big' (at size)"
"""

from __future__ import annotations

import re

__all__ = [
    "MAX_LINE",
    "build_error",
    "elide",
    "first_line",
    "join_key",
    "parser_line",
    "root_cause",
    "short_line",
    "shown_value",
    "split_key",
]

_KEY = re.compile(r"""^\s*Parser key ["']([^"']*)["']:\s*(.*)$""")
_AT = re.compile(r"^(.*) \(at ([^()\s]+)\)$")
_EXPECTED = re.compile(r"^Expected a (.+?)\. Got value: (.*)$")
_CLASS = re.compile(r"<class '([^']+)'>")
_LIMIT = 60


#: The longest error line blindkit prints (characters); longer lines are elided.
MAX_LINE = 300

#: Characters of a long value kept in a message.
_KEEP = 40


def elide(text: str, keep: int = _KEEP) -> str:
    """``text`` itself when short, else its start, ``…`` and its length.

    Example:
        >>> elide("a" * 20_000_000)
        'aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa… (20,000,000 characters)'
    """
    text = str(text)
    if len(text) <= keep + 20:
        return text
    return f"{text[:keep]}… ({len(text):,} characters)"


def shown_value(value: object, keep: int = _KEEP) -> str:
    """``repr(value)`` for a message, a long string as ``'aaaa…' (N characters)``."""
    if isinstance(value, str) and len(value) > keep + 20:
        return f"{value[:keep]!r}"[:-1] + f"…' ({len(value):,} characters)"
    return elide(repr(value), keep)


def _type_name(text: str) -> str:
    """``<class 'int'>`` -> ``int``; ``<class 'pkg.mod.Cls'>`` -> ``Cls``."""
    return _CLASS.sub(lambda m: m.group(1).rsplit(".", 1)[-1], text).strip()


def _short(text: str) -> str:
    text = text.strip()
    return text if len(text) <= _LIMIT else text[: _LIMIT - 3] + "..."


def split_key(line: str) -> tuple[str, str | None]:
    """``"MESSAGE (at KEY)"`` -> ``("MESSAGE", "KEY")``; a line without a key -> ``(line, None)``."""
    m = _AT.match(line.strip())
    return (m.group(1), m.group(2)) if m else (line.strip(), None)


def join_key(outer: str | None, inner: str | None) -> str | None:
    """The dotted key of ``inner`` (a key of a component's arguments) under ``outer``."""
    if not outer or outer == "config":
        return inner
    if not inner:
        return outer
    if inner.startswith(outer + "."):
        return inner
    return (
        f"{outer}.init_args.{inner}" if not inner.startswith("init_args.") else f"{outer}.{inner}"
    )


def _subtypes(lines: list[str]) -> list[str]:
    for ln in lines:
        if ln.startswith("Subtypes:"):
            inner = ln.partition(":")[2].strip().removeprefix("[").removesuffix("]")
            parts = [_type_name(p) for p in re.split(r",\s*(?![^\[]*\])", inner) if p.strip()]
            return [p for p in parts if p != "NoneType"]
    return []


def _errors(lines: list[str]) -> list[str]:
    out: list[str] = []
    inside = False
    for ln in lines:
        if ln.startswith("Errors:"):
            inside = True
            continue
        if inside and ln.startswith("- "):
            out.append(ln[2:].strip())
        elif inside and not ln.startswith("- ") and ln.startswith(("Given", "Subtypes")):
            inside = False
    return out


def _given(lines: list[str]) -> str | None:
    for ln in lines:
        if ln.startswith("Given value:"):
            return _short(ln.partition(":")[2])
    return None


def _message(text: str) -> str:
    """A plain jsonargparse message (no key header) in blindkit's words."""
    m = _EXPECTED.match(text.strip())
    if m:
        return f"expected {_type_name(m.group(1))}, got {_short(m.group(2))!r}"
    return text.strip()


def parser_line(message: str) -> str:
    """The most specific line of a jsonargparse error, as ``MESSAGE (at KEY)``.

    Union-typed keys name the types they accept; an error inside a component's arguments
    names the full dotted key. Long values are elided (:func:`short_line`).
    """
    return short_line(_parser_line(message))


def _parser_line(message: str) -> str:
    raw = [ln.strip() for ln in str(message).splitlines() if ln.strip()]
    if not raw:
        return "invalid arguments"
    key: str | None = None
    m = _KEY.match(raw[0])
    if m:
        key = m.group(1)
        raw = ([m.group(2)] if m.group(2) else []) + raw[1:]
    if not raw:
        return f"invalid value (at {key})" if key else "invalid arguments"
    lines = raw
    head = lines[0]
    if head.startswith("Does not validate against any of the Union subtypes"):
        rest, at = split_key(head)
        if at is not None:  # already reduced to one line by a nested parser
            return _with_key(rest, join_key(key, at))
        errors = [e for e in _errors(lines) if "NoneType" not in e]
        nested = [split_key(e) for e in errors]
        for text, inner_key in nested:
            if inner_key is not None:
                return _with_key(_message(text), join_key(key, inner_key))
        for text, _ in nested:
            if not text.startswith(("Expected a", "Does not validate")):
                return _with_key(_message(text), key)
        types = _subtypes(lines)
        given = _given(lines)
        expected = (
            f"{', '.join(types[:-1])} or {types[-1]}"
            if len(types) > 1
            else types[0]
            if types
            else "another type"
        )
        got = f", got {given}" if given else ""
        return _with_key(f"expected {expected}{got}", key)
    head_text, at = split_key(head)
    if at is not None:
        return _with_key(_message(head_text), join_key(key, at))
    for pattern in ("is not accepted", "is not expected", "Import path", "does not exist"):
        for ln in lines:
            if pattern in ln:
                return _with_key(ln, key)
    return _with_key(_message(head), key)


def _with_key(text: str, key: str | None) -> str:
    if not key or f"'{key}'" in text or f'"{key}"' in text:
        return text
    return f"{text} (at {key})"


def root_cause(exc: BaseException) -> BaseException:
    """The exception at the bottom of ``exc``'s ``__cause__``/``__context__`` chain."""
    seen = {id(exc)}
    while True:
        nxt = exc.__cause__ or exc.__context__
        if nxt is None or id(nxt) in seen:
            return exc
        seen.add(id(nxt))
        exc = nxt


def _building(exc: BaseException) -> str | None:
    """The class whose constructor raised ``exc``.

    jsonargparse's instantiator frame names it; else the outermost ``__init__`` does.
    """
    tb = exc.__traceback__
    built = init = None
    while tb is not None:
        frame = tb.tb_frame
        if frame.f_code.co_name == "default_class_instantiator":
            cls = frame.f_locals.get("class_type")
            if isinstance(cls, type):
                built = cls
        elif frame.f_code.co_name == "__init__" and init is None and "self" in frame.f_locals:
            init = type(frame.f_locals["self"])
        tb = tb.tb_next
    cls = built or init
    return None if cls is None else f"{cls.__module__}.{cls.__qualname__}"


def build_error(exc: BaseException) -> str:
    """``cannot build CLASS: Type: first line`` for an error raised while building components."""
    cause = root_cause(exc)
    what = _building(cause)
    return f"cannot build {what or 'the components'}: {first_line(cause)}"


def first_line(exc: BaseException) -> str:
    """``Type: first line`` of an exception's message (``Type`` alone when it has none).

    Long words of it (a value a library repeats in full) are elided (:func:`short_line`).
    """
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    name = type(exc).__name__
    return short_line(f"{name}: {lines[0]}") if lines else name


_LONG_WORD = re.compile(r"\S{400,}")  # a word this long is a value, not a path


def short_line(line: str) -> str:
    """``line`` with every word longer than a value may be shown elided (:func:`elide`)."""
    return _LONG_WORD.sub(lambda m: elide(m.group(0)), line)
