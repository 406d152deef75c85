"""``blindkit experiment NAME``: whole experiment chains (data, training, evaluation, report)."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Sequence

__all__ = ["EXPERIMENTS", "main"]

#: name -> (``module:function`` taking argv and returning an exit code, help).
EXPERIMENTS: dict[str, tuple[str, str]] = {
    "quickstart": (
        "blindkit.cli.experiment_quickstart:main",
        "the main job: car-blind training on generated data, evaluation, report",
    ),
    "blindness": (
        "blindkit.cli.experiment_blindness:main",
        "the ablation of the Siamese objective: baseline and blind variants, held-out scores",
    ),
    "carpark": (
        "blindkit.cli.experiment_carpark:main",
        "the paper's car-park localisation tables (cross-floor, cross-run)",
    ),
}


def _available(target: str) -> bool:
    try:
        return importlib.util.find_spec(target.partition(":")[0]) is not None
    except ModuleNotFoundError:
        return False


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit experiment``."""
    args = list(argv)
    names = {k: v for k, v in EXPERIMENTS.items() if _available(v[0])}
    if not args or args[0] in ("-h", "--help") or args[0] not in names:
        bad = bool(args) and args[0] not in ("-h", "--help")
        out = sys.stderr if bad else sys.stdout
        if bad:
            print(f"blindkit experiment: error: unknown experiment {args[0]!r}", file=out)
        print("usage: blindkit experiment NAME [ARGS]\n\nexperiments:", file=out)
        for name, (_, help_) in sorted(names.items()):
            print(f"  {name:<12} {help_}", file=out)
        return 2 if bad else 0
    module, _, func = names[args[0]][0].partition(":")
    return int(getattr(importlib.import_module(module), func)(args[1:]) or 0)
