"""``blindkit fit | validate | test | predict``: the command line of :mod:`blindkit.engine`.

The ``--config`` values are the recipes (files or shipped names, read by
:func:`blindkit.engine.load`); every other argument is parsed by the engine's LightningCLI
(:class:`blindkit.engine.RecipeCLI`) on top of them, so ``blindkit fit --help`` lists every
option. The recipes come first and the other arguments win, wherever they stand on the line.

``fit`` ends by naming its checkpoint, or saying that none was written (the recipe turned
checkpointing off). Stopped by ``SIGTERM`` or Ctrl-C, it saves ``last.ckpt``, prints the
command that resumes it and exits 143 or 130, as a shell reports a signal.
"""

from __future__ import annotations

import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from blindkit import engine
from blindkit.files import shown_text
from blindkit.tasks.last_checkpoint import stop_on_sigterm

__all__ = ["main", "resume_command", "split_configs"]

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
    try:
        with stop_on_sigterm():
            return _run(stage, rest)
    except engine.TrainingStopped as stop:  # outside the training steps: nothing to resume
        print(shown_text(f"blindkit: {stop}"), file=sys.stderr)
        return stop.exit_code


def _run(stage: str, rest: list[str]) -> int:
    configs, flags = split_configs(rest)
    try:
        built = engine.build(configs, args=flags, stage=stage)
    except SystemExit as exc:  # --help, --print_config
        return exc.code if isinstance(exc.code, int) else 0 if exc.code is None else 2
    try:
        result = engine.run(built)
    except engine.TrainingStopped as stop:
        if built.trainer.is_global_zero:
            _say_stopped(stop, [stage, *rest])
        return stop.exit_code
    if stage == "fit" and built.trainer.is_global_zero:
        if result.checkpoint is not None:
            _say_checkpoint(built, result.checkpoint)
        else:
            print(
                f"blindkit: no checkpoint written (trainer.enable_checkpointing is false); "
                f"trained {built.trainer.global_step} steps",
                file=sys.stderr,
            )
    return 0


def resume_command(args: Sequence[str], checkpoint: Path) -> str:
    """The command line of ``args`` (``fit ...``) resuming from ``checkpoint``."""
    kept: list[str] = []
    skip = False
    for arg in args:
        if skip:
            skip = False
            continue
        if arg == "--ckpt_path":
            skip = True
            continue
        if arg.startswith("--ckpt_path="):
            continue
        kept.append(arg)
    words = ["blindkit", *kept, "--ckpt_path", str(checkpoint)]
    return shlex.join(words)


def _say_stopped(stop: engine.TrainingStopped, args: Sequence[str]) -> None:
    """Say what stopped ``fit`` and how to resume it."""
    if stop.checkpoint is None:
        print(shown_text(f"blindkit: {stop}"), file=sys.stderr)
        return
    print(
        shown_text(
            f"blindkit: stopped by {stop.signal} at step {stop.step}; resume with: "
            f"{resume_command(args, stop.checkpoint)}"
        ),
        file=sys.stderr,
    )


def _say_checkpoint(built: engine.Built, last: Path) -> None:
    """End ``blindkit fit`` by saying where the checkpoints are."""
    best = getattr(built.trainer.checkpoint_callback, "best_model_path", "")
    extra = f" (best: {best})" if best and Path(best) != last else ""
    print(shown_text(f"blindkit: checkpoint: {last}{extra}"), file=sys.stderr)
