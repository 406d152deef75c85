"""``blindkit fit | validate | test | predict``: the command line of :mod:`blindkit.engine`.

The ``--config`` values are the recipes (files or shipped names, read by
:func:`blindkit.engine.load`); every other argument is parsed by the engine's LightningCLI
(:class:`blindkit.engine.RecipeCLI`) on top of them, so ``blindkit fit --help`` lists every
option. The recipes come first and the other arguments win, wherever they stand on the line.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from blindkit import engine

__all__ = ["main", "split_configs"]

_CONFIG_FLAGS = ("--config", "-c")


def split_configs(args: Sequence[str]) -> tuple[list[str], list[str]]:
    """``--config``/``-c`` values (in order) and the other arguments.

    Raises:
        engine.EngineError: a ``--config`` without a value.
    """
    configs: list[str] = []
    rest: list[str] = []
    args = list(args)
    i = 0
    while i < len(args):
        arg = args[i]
        flag, eq, value = arg.partition("=")
        if eq and flag in _CONFIG_FLAGS:
            configs.append(value)
        elif arg in _CONFIG_FLAGS:
            if i + 1 >= len(args):
                raise engine.EngineError(f"{arg}: expected a recipe file or shipped recipe name")
            configs.append(args[i + 1])
            i += 1
        else:
            rest.append(arg)
        i += 1
    return configs, rest


def main(args: Sequence[str]) -> int:
    """Run ``args`` (``fit --config RECIPE ...``); returns the exit status.

    Raises:
        blindkit.errors.BlindkitError: one line naming the recipe and the key.
    """
    stage, *rest = list(args)
    configs, flags = split_configs(rest)
    try:
        built = engine.build(configs, args=flags, stage=stage)
    except SystemExit as exc:  # --help, --print_config
        return exc.code if isinstance(exc.code, int) else 0 if exc.code is None else 2
    result = engine.run(built)
    if stage == "fit" and built.trainer.is_global_zero and result.checkpoint is not None:
        _say_checkpoint(built, result.checkpoint)
    return 0


def _say_checkpoint(built: engine.Built, last: Path) -> None:
    """End ``blindkit fit`` by saying where the checkpoints are."""
    best = getattr(built.trainer.checkpoint_callback, "best_model_path", "")
    extra = f" (best: {best})" if best and Path(best) != last else ""
    print(f"blindkit: checkpoint: {last}{extra}", file=sys.stderr)
