"""The ``blindkit`` console script.

``fit``, ``validate``, ``test`` and ``predict`` go to :mod:`blindkit.engine` (LightningCLI);
the other commands are small argparse programs under ``blindkit.cli``, listed in
:data:`~blindkit.cli.commands.COMMANDS` and dispatched by :mod:`blindkit.cli.dispatch`.
Plugins (declared entry points, ``--plugins PATH`` and ``BLINDKIT_PLUGINS``) are imported
before anything parses, so their short names resolve in recipes.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from blindkit.allocator import retain_freed_memory
from blindkit.cli import messages
from blindkit.cli.commands import COMMANDS
from blindkit.error_lines import short_line
from blindkit.errors import BlindkitError
from blindkit.files import shown_text
from blindkit.registry import PLUGIN_PATH_ENV, PluginError, load_plugins
from blindkit.trust import allow_import

__all__ = ["COMMANDS", "main"]

LIGHTNING_COMMANDS = ("fit", "validate", "test", "predict")
_NO_GROUP = "blindkit.no-entry-points"  # loads only the paths given


def _usage() -> str:
    lines = [
        "usage: blindkit [--plugins PATH ...] [--allow-import MODULE ...] COMMAND [ARGS]",
        "",
        "Neural Blindness: train encoders that cannot represent chosen object classes.",
        "",
        "training (LightningCLI; `blindkit fit --help` lists every option):",
        "  fit        train a model from a recipe: blindkit fit --config RECIPE",
        "  validate   run validation on a checkpoint",
        "  test       run the test loop",
        "  predict    run prediction",
        "",
        "other commands:",
    ]
    lines += COMMANDS.listing()
    lines += [
        "",
        "options:",
        "  --plugins PATH  import a local plugin file or package first (repeatable); also",
        "                  read from BLINDKIT_PLUGINS. Installed entry points load by themselves.",
        "  --allow-import MODULE  let recipes import MODULE (repeatable); by default only",
        "                  registered components, blindkit.*, torch.*, lightning.* and plugins",
        "  --verbose       on an error, also print the errors behind its one line (tracebacks)",
    ]
    return "\n".join(lines)


def _split_option(argv: list[str], option: str) -> tuple[list[str], list[str]]:
    """The values of a repeatable top-level ``option``, and the other arguments."""
    values: list[str] = []
    rest: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] == option and i + 1 < len(argv):
            values.append(argv[i + 1])
            i += 2
            continue
        if argv[i].startswith(option + "="):
            values.append(argv[i].split("=", 1)[1])
        else:
            rest.append(argv[i])
        i += 1
    return values, rest


def _split_plugins(argv: list[str]) -> tuple[list[str], list[str]]:
    return _split_option(argv, "--plugins")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``blindkit`` command line; returns the exit status.

    Every error is one ``error:`` line on stderr and exit status 2; ``--verbose`` (anywhere
    on the line, or ``BLINDKIT_VERBOSE=1``) prints the errors behind it, tracebacks included.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    _printable_streams()
    verbose = "--verbose" in args
    args = [a for a in args if a != "--verbose"]
    saved = messages.VERBOSE
    messages.VERBOSE = saved or verbose
    try:
        return _run(args)
    except KeyboardInterrupt:
        print("blindkit: interrupted", file=sys.stderr)
        return 130
    except BlindkitError as exc:  # every error blindkit raises on purpose: its first line
        return messages.report("blindkit", exc)
    except Exception as exc:  # the last guard: a bug or an unforeseen input, still one line
        messages.print_details(exc)
        hint = "" if messages.VERBOSE else " (blindkit --verbose ... shows the traceback)"
        line = shown_text(short_line(messages.first_line(exc)))
        print(f"blindkit: error: {line}{hint}", file=sys.stderr)
        return 2
    finally:
        messages.VERBOSE = saved


def _printable_streams() -> None:
    """Let stdout print any file name: one that is not UTF-8 comes out escaped, never raises.

    (stderr already does this; messages print names through :func:`blindkit.files.shown`.)
    """
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None and getattr(stream, "errors", "") == "strict":
            with contextlib.suppress(ValueError, OSError):  # a closed or detached stream
                reconfigure(errors="backslashreplace")


def _run(args: list[str]) -> int:
    paths, args = _split_plugins(args)
    allowed, args = _split_option(args, "--allow-import")
    for module in allowed:
        allow_import(module)
    missing = [p for p in paths if not Path(p).expanduser().exists()]
    if missing:  # named on the command line: an error, not a warning to scroll past
        line = f"blindkit: error: --plugins {shown_text(missing[0])}: no such file or folder"
        print(line, file=sys.stderr)
        return 2
    load_plugins(use_env=True)  # entry points and BLINDKIT_PLUGINS: a failure is a warning
    if paths:  # named on the command line: a failure is an error
        try:
            load_plugins(paths, entry_point_group=_NO_GROUP, use_env=False, strict=True)
        except PluginError as exc:
            return messages.report("blindkit", f"--plugins: {exc}", exc)
    env = [p for p in os.environ.get(PLUGIN_PATH_ENV, "").split(os.pathsep) if p]
    for p in (*paths, *env):  # the user named these: recipes may import from them
        allow_import(Path(p).expanduser().resolve().stem)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    if args[0] in ("-V", "--version"):
        from blindkit import __version__

        print(f"blindkit {__version__}")
        return 0
    command = args[0]
    retain_freed_memory()  # one process per command: its steps reuse freed pages
    if command in LIGHTNING_COMMANDS:
        from blindkit.cli.lightning import main as run_stage

        return run_stage(args)
    sub = COMMANDS.find(command)
    if sub is None:
        print(f"blindkit: error: unknown command {command!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    return sub.run(args[1:])


if __name__ == "__main__":
    raise SystemExit(main())
