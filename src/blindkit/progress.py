"""Progress output that suits a terminal and a log file alike.

On a terminal, progress is the usual redrawn bar. When stderr is not a terminal (a log file, a
scheduler's output, CI), a redrawn bar writes a carriage-return frame per update: the quickstart
log used to be 490 KB of them. There:

- :func:`bar` (a ``tqdm`` for blindkit's own loops: rendering, evaluation, removal) redraws at
  most every :data:`LOG_INTERVAL_S` seconds;
- :class:`~blindkit.tasks.progress_bar.LogProgressBar`, which ``blindkit fit`` puts in place
  of Lightning's default bar,
  prints a plain line at most every :data:`LOG_INTERVAL_S` seconds, one per validation and
  one at the end:
  ``fit: epoch 0 step 120/1500 (8%) 2.1 it/s eta 10:57 loss=0.123``.

Example:
    >>> import io
    >>> with bar(total=3, desc="demo", file=io.StringIO()) as b:
    ...     _ = b.update(3)
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from typing import IO, Any, TypeVar

from tqdm import tqdm

from blindkit.errors import BlindkitError

__all__ = ["LOG_INTERVAL_S", "PROGRESS_ENV", "ProgressError", "bar", "is_terminal", "lines_wanted"]

#: The environment variable that picks the training progress output (auto, bar, lines).
PROGRESS_ENV = "BLINDKIT_PROGRESS"

T = TypeVar("T")

#: Seconds between two progress lines (or redraws) when stderr is not a terminal.
LOG_INTERVAL_S = 30.0


class ProgressError(BlindkitError, ValueError):
    """``BLINDKIT_PROGRESS`` holds a value that is not ``auto``, ``bar`` or ``lines``."""


def is_terminal(stream: IO[str] | None = None) -> bool:
    """Whether ``stream`` (default: stderr) is an interactive terminal."""
    s = sys.stderr if stream is None else stream
    try:
        return bool(s.isatty())
    except (AttributeError, ValueError):  # closed or replaced streams
        return False


def bar(
    iterable: Iterable[T] | None = None,
    total: float | None = None,
    desc: str = "",
    disable: bool = False,
    file: IO[str] | None = None,
    **kwargs: Any,
) -> tqdm[T]:
    """A ``tqdm`` bar on stderr that redraws rarely (every 30 s) when that is not a terminal."""
    out = sys.stderr if file is None else file
    if not is_terminal(out):
        kwargs.setdefault("mininterval", LOG_INTERVAL_S)
        kwargs.setdefault("maxinterval", LOG_INTERVAL_S * 4)
    return tqdm(iterable, total=total, desc=desc, disable=disable, file=out, **kwargs)


def lines_wanted() -> bool:
    """Whether training progress should be plain lines (``BLINDKIT_PROGRESS``, else stderr).

    ``BLINDKIT_PROGRESS`` chooses: ``auto`` (the default: lines when stderr is not a
    terminal), ``bar`` (always the redrawn bar) or ``lines`` (always lines).

    Raises:
        ProgressError: ``BLINDKIT_PROGRESS`` holds another value.
    """
    mode = os.environ.get(PROGRESS_ENV, "auto")
    if mode not in ("auto", "bar", "lines"):
        raise ProgressError(f"{PROGRESS_ENV}={mode!r}: expected auto, bar or lines")
    return mode == "lines" or (mode == "auto" and not is_terminal())
