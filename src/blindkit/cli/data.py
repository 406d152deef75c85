"""``blindkit data ACTION``: commands that make data (each action lives beside its data code)."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Sequence

__all__ = ["DATA_COMMANDS", "main"]

#: action -> (``module:function`` taking argv and returning an exit code, help).
DATA_COMMANDS: dict[str, tuple[str, str]] = {
    "overlay-set": ("blindkit.cli.data_overlay_set:main", "write a fixed evaluation overlay set"),
    "preview": ("blindkit.cli.data_preview:main", "write a grid of what a recipe trains on"),
    "carpark": ("blindkit.cli.data_carpark:main", "render the car-park simulator to disk"),
}


def _available(target: str) -> bool:
    module = target.partition(":")[0]
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit data``."""
    args = list(argv)
    actions = {k: v for k, v in DATA_COMMANDS.items() if _available(v[0])}
    if not args or args[0] in ("-h", "--help") or args[0] not in actions:
        out = sys.stdout if not args or args[0] in ("-h", "--help") else sys.stderr
        if args and args[0] not in ("-h", "--help"):
            print(f"blindkit data: error: unknown action {args[0]!r}", file=out)
        print("usage: blindkit data ACTION [ARGS]\n\nactions:", file=out)
        for name, (_, help_) in sorted(actions.items()):
            print(f"  {name:<12} {help_}", file=out)
        return 0 if out is sys.stdout else 2
    module, _, func = actions[args[0]][0].partition(":")
    return int(getattr(importlib.import_module(module), func)(args[1:]) or 0)
