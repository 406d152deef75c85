"""Checked command-line options: one-line errors, before any work starts.

:class:`OneLineParser` is an :class:`argparse.ArgumentParser` whose errors are a single
``PROG: error: MESSAGE`` line (exit status 2, no usage block); the ``type=`` helpers reject
out-of-range numbers, devices that are not there and output paths that cannot be written,
so a bad option never costs a run.

Example:
    >>> p = OneLineParser(prog="demo")
    >>> _ = p.add_argument("--batch-size", type=int_in_range(1), default=16)
    >>> p.parse_args(["--batch-size", "4"]).batch_size
    4
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn, TypeVar

from blindkit.files import not_writable, shown, shown_text
from blindkit.recipe_values import MAX_SEED

__all__ = [
    "OneLineParser",
    "add_no_progress",
    "add_overwrite",
    "command_parser",
    "device",
    "float_above",
    "float_in_range",
    "int_in_range",
    "not_writable",
    "output_file",
    "output_folder",
    "seed_type",
]


def command_parser(command: str, description: str) -> OneLineParser:
    """The :class:`OneLineParser` of ``blindkit COMMAND`` (its ``prog`` names the command)."""
    return OneLineParser(prog=f"blindkit {command}", description=description)


def add_overwrite(p: argparse.ArgumentParser, replaces: str) -> None:
    """``--overwrite``: replace ``replaces``; without it, existing results are refused."""
    p.add_argument(
        "--overwrite", action="store_true", help=f"replace {replaces} (refused otherwise)"
    )


def add_no_progress(p: argparse.ArgumentParser) -> None:
    """``--no-progress``: no progress bars (for logs and CI)."""
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


N = TypeVar("N", int, float)


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line naming the option."""

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE`` on stderr and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {shown_text(message)} (see {self.prog} --help)\n")


def _number(
    convert: Callable[[str], N], expected: str, problem: Callable[[N, str], str | None]
) -> Callable[[str], N]:
    """An ``argparse`` type: ``convert(text)``, refused with ``problem(value, text)`` if any."""

    def parse(text: str) -> N:
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        why = problem(value, text)
        if why is not None:
            raise argparse.ArgumentTypeError(why)
        return value

    return parse


def _bounds(low: float, high: float | None, fmt: str = "") -> str:
    if high is None:
        return f"at least {low:{fmt}}"
    return f"between {low:{fmt}} and {high:{fmt}}"


def int_in_range(low: int, high: int | None = None) -> Callable[[str], int]:
    """An ``argparse`` type: an integer in ``[low, high]`` (no upper bound when ``None``)."""

    def problem(value: int, text: str) -> str | None:
        if value < low or (high is not None and value > high):
            return f"must be {_bounds(low, high)}, got {value}"
        return None

    return _number(int, "an integer", problem)


#: ``type=`` of every ``--seed`` option: an int in ``[0, 2**32 - 1]`` (what numpy and Lightning
#: seed with), as ``seed_everything`` in a recipe (:data:`blindkit.recipe_values.MAX_SEED`).
seed_type: Callable[[str], int] = int_in_range(0, MAX_SEED)


def float_above(low: float) -> Callable[[str], float]:
    """An ``argparse`` type: a finite number greater than ``low``."""

    def problem(value: float, text: str) -> str | None:
        if not math.isfinite(value) or value <= low:
            return f"must be a finite number above {low:g}, got {text}"
        return None

    return _number(float, "a number", problem)


def float_in_range(low: float, high: float | None = None) -> Callable[[str], float]:
    """An ``argparse`` type: a finite number in ``[low, high]`` (no upper bound when ``None``)."""

    def problem(value: float, text: str) -> str | None:
        if not math.isfinite(value) or value < low or (high is not None and value > high):
            return f"must be a finite number {_bounds(low, high, 'g')}, got {text}"
        return None

    return _number(float, "a number", problem)


def device(text: str) -> str:
    """An ``argparse`` type: a torch device that this machine has (``cpu``, ``cuda:1``...)."""
    import torch

    try:
        dev = torch.device(text)
    except (RuntimeError, ValueError):
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a torch device (cpu, cuda, cuda:1)"
        ) from None
    if dev.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise argparse.ArgumentTypeError(f"{text}: no CUDA GPU is available here")
        if dev.index is not None and dev.index >= count:
            raise argparse.ArgumentTypeError(f"{text}: only {count} CUDA GPU(s) here")
    elif dev.type == "mps" and not torch.backends.mps.is_available():
        raise argparse.ArgumentTypeError(f"{text}: MPS is not available here")
    elif dev.type not in ("cpu", "cuda", "mps"):
        raise argparse.ArgumentTypeError(f"{text}: use cpu, cuda[:N] or mps")
    return text


def _writable_parent(path: Path) -> str | None:
    """Why the folders above ``path`` cannot hold it (``None``: they can)."""
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                return f"{shown(path)} is under the file {shown(parent)}"
            if not os.access(parent, os.W_OK | os.X_OK):
                why = not_writable(parent)
                return f"{shown(path)}: the folder {shown(parent)} is not writable: {why}"
            return None
    return None


def output_folder(text: str) -> str:
    """An ``argparse`` type: a folder that exists or can be made (not a file, not under one)."""
    path = Path(text)
    if path.exists():
        if not path.is_dir():
            raise argparse.ArgumentTypeError(f"{shown(path)} is a file, not a folder")
        if not os.access(path, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(
                f"the folder {shown(path)} is not writable: {not_writable(path)}"
            )
        return text
    problem = _writable_parent(path)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return text


def output_file(text: str) -> str:
    """An ``argparse`` type: a file path that can be written (not a folder, not under a file)."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{shown(path)} is a folder; give a file name")
    problem = _writable_parent(path)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return text
