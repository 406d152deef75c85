"""Printing one-line errors: ``PROG: error: LINE``, and the chain behind it with ``--verbose``.

The lines themselves come from :mod:`blindkit.error_lines` (re-exported here).
"""

from __future__ import annotations

import os
import sys
import traceback
from typing import TextIO

from blindkit.error_lines import (
    build_error,
    first_line,
    join_key,
    parser_line,
    root_cause,
    short_line,
    split_key,
)
from blindkit.errors import BlindkitError
from blindkit.files import os_reason, shown, shown_text

__all__ = [
    "VERBOSE",
    "build_error",
    "first_line",
    "join_key",
    "parser_line",
    "print_details",
    "report",
    "report_write",
    "root_cause",
    "split_key",
]


#: Set by ``blindkit --verbose`` (or ``BLINDKIT_VERBOSE=1``): errors also print the chain of
#: library errors behind their one line, tracebacks included.
VERBOSE = os.environ.get("BLINDKIT_VERBOSE", "") not in ("", "0")


def print_details(exc: BaseException | None, file: TextIO | None = None) -> None:
    """With :data:`VERBOSE`, print ``exc`` and every error behind it, suppressed ones too."""
    if not VERBOSE or exc is None:
        return
    out = file or sys.stderr
    chain: list[BaseException] = []
    while exc is not None and exc not in chain:
        chain.append(exc)
        exc = exc.__cause__ or exc.__context__
    for e in reversed(chain):
        out.write("".join(traceback.format_exception(type(e), e, e.__traceback__, chain=False)))
        out.write("\n")


def report(prog: str, exc: BaseException | str, cause: BaseException | None = None) -> int:
    """Print ``PROG: error: ONE LINE`` (details first with ``--verbose``); returns 2.

    Args:
        prog: the command, e.g. ``blindkit evaluate``.
        exc: the error (its first line is printed) or the line itself.
        cause: the exception whose chain ``--verbose`` prints (default: ``exc``).
    """
    print_details(cause if cause is not None else exc if isinstance(exc, BaseException) else None)
    text = str(exc).strip().splitlines()
    line = text[0] if text else type(exc).__name__
    print(f"{prog}: error: {shown_text(short_line(line))}", file=sys.stderr)
    return 2


def report_write(prog: str, exc: OSError, target: object) -> int:
    """Report a failed write: blindkit's own line, or ``cannot write FILE: REASON``; returns 2.

    Args:
        prog: the command, e.g. ``blindkit remove``.
        exc: the error; a :class:`~blindkit.files.FileError` already names its file.
        target: what the command was writing (named when ``exc`` names no file).
    """
    if isinstance(exc, BlindkitError):
        return report(prog, exc)
    where = exc.filename if exc.filename else target
    return report(prog, f"cannot write {shown(where)}: {os_reason(exc)}", exc)  # type: ignore[arg-type]
