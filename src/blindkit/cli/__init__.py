"""The ``blindkit`` console script.

``fit``, ``validate``, ``test`` and ``predict`` go to :class:`BlindkitCLI` (LightningCLI);
the other commands are small argparse programs listed in :data:`COMMANDS`. Plugins (declared
entry points, ``--plugins PATH`` and ``BLINDKIT_PLUGINS``) are imported before anything
parses, so their short names resolve in recipes.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Sequence
from pathlib import Path

from blindkit.cli.experiment import EXPERIMENTS
from blindkit.registry import load_plugins

__all__ = ["COMMANDS", "main"]

LIGHTNING_COMMANDS = ("fit", "validate", "test", "predict")

#: name -> (``module:function`` taking the remaining argv and returning an exit code, help).
COMMANDS: dict[str, tuple[str, str]] = {
    "plugins": ("blindkit.cli.plugins:main", "list registered components and their origin"),
    "data": ("blindkit.cli.data:main", "make data: overlay-set, preview, carpark"),
    "evaluate": (
        "blindkit.cli.evaluate:main",
        "score blindness of a checkpoint (metrics + report)",
    ),
    "remove": ("blindkit.cli.remove:main", "decode images through a blind model, no mask"),
    "export": (
        "blindkit.cli.export:main",
        "export the encoder or the autoencoder (onnx, pt2, torchscript)",
    ),
    "experiment": (
        "blindkit.cli.experiment:main",
        f"run a whole experiment chain ({', '.join(EXPERIMENTS)})",
    ),
    "recipe": ("blindkit.cli.recipe:main", "list, show and validate recipes"),
}


def _usage() -> str:
    lines = [
        "usage: blindkit [--plugins PATH ...] COMMAND [ARGS]",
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
    lines += [
        f"  {name:<10} {help_}"
        for name, (target, help_) in sorted(COMMANDS.items())
        if _available(target)
    ]
    lines += [
        "",
        "options:",
        "  --plugins PATH  import a local plugin file or package first (repeatable); also",
        "                  read from BLINDKIT_PLUGINS. Installed entry points load by themselves.",
    ]
    return "\n".join(lines)


def _available(target: str) -> bool:
    try:
        return importlib.util.find_spec(target.partition(":")[0]) is not None
    except ModuleNotFoundError:
        return False


def _split_plugins(argv: list[str]) -> tuple[list[str], list[str]]:
    paths: list[str] = []
    rest: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] == "--plugins" and i + 1 < len(argv):
            paths.append(argv[i + 1])
            i += 2
            continue
        if argv[i].startswith("--plugins="):
            paths.append(argv[i].split("=", 1)[1])
        else:
            rest.append(argv[i])
        i += 1
    return paths, rest


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``blindkit`` command line; returns the exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    paths, args = _split_plugins(args)
    missing = [p for p in paths if not Path(p).expanduser().exists()]
    if missing:  # named on the command line: an error, not a warning to scroll past
        print(f"blindkit: error: --plugins {missing[0]}: no such file or folder", file=sys.stderr)
        return 2
    load_plugins(paths)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    if args[0] in ("-V", "--version"):
        from blindkit import __version__

        print(f"blindkit {__version__}")
        return 0
    command = args[0]
    if command in LIGHTNING_COMMANDS:
        from blindkit.cli.lightning import BlindkitCLI

        saved, sys.argv = sys.argv, sys.argv[:1]  # args are passed explicitly
        try:
            BlindkitCLI(args=args)
        except SystemExit as exc:
            return int(exc.code or 0)
        finally:
            sys.argv = saved
        return 0
    if command not in COMMANDS or not _available(COMMANDS[command][0]):
        print(f"blindkit: error: unknown command {command!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module, _, func = COMMANDS[command][0].partition(":")
    return int(getattr(importlib.import_module(module), func)(args[1:]) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
