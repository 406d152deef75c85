"""``blindkit fit | validate | test | predict``: a LightningCLI over the registry."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import yaml
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

from blindkit.checkpoint import CheckpointError
from blindkit.cli.messages import build_error, parser_line, report, split_key
from blindkit.cli.resume import ResumeCheckpoint, check_weights, read_resume_checkpoint
from blindkit.recipe import RecipeError, load_recipe, merge, validate_recipe
from blindkit.registry import REGISTRY
from blindkit.tasks.last_checkpoint import ensure_last_checkpoint, last_checkpoint_path
from blindkit.trust import import_refusal, looks_importable

__all__ = ["BlindkitCLI", "preprocess_args"]

_CONFIG_FLAGS = ("--config", "-c")


class CLIError(SystemExit):
    """Exit with one line on stderr (status 2); ``--verbose`` prints ``cause``'s chain first."""

    def __init__(self, message: str, cause: BaseException | None = None) -> None:
        report("blindkit", message, cause)
        super().__init__(2)


class _ParseFailure(Exception):
    """A parser error, as one line; nested parsers' failures reach the top one as text."""


def _flag_value(arg: str, flags: Sequence[str]) -> tuple[str, str] | None:
    for f in flags:
        if arg.startswith(f + "="):
            return f, arg[len(f) + 1 :]
    return None


def preprocess_args(args: Sequence[str]) -> list[str]:
    """The arguments of :func:`_preprocess` (recipes inlined, short names resolved)."""
    return _preprocess(args)[0]


def _preprocess(args: Sequence[str]) -> tuple[list[str], dict[str, Any], list[str]]:
    """Resolve recipe names and registry short names before LightningCLI parses.

    Returns:
        The arguments, the merged recipes and their names.

    ``--config NAME`` may name a shipped recipe; each recipe is read with ``safe_load``, its
    version checked, its short names resolved, its keys checked against the constructors,
    and handed on as an inline YAML string. ``--model blind``/``--data synthetic-shapes``
    short names on the command line are resolved too.

    Raises:
        CLIError: a one-line message naming the file and key.
    """
    out: list[str] = []
    merged: dict[str, Any] = {}
    sources: list[str] = []
    i = 0
    args = list(args)
    while i < len(args):
        arg = args[i]
        value: str | None = None
        fv = _flag_value(arg, _CONFIG_FLAGS)
        if fv is not None:
            value = fv[1]
        elif arg in _CONFIG_FLAGS and i + 1 < len(args):
            value = args[i + 1]
            i += 1
        if value is not None:
            try:
                cfg = load_recipe(value)
            except RecipeError as exc:
                raise CLIError(str(exc)) from None
            merged = merge(merged, cfg)
            sources.append(value)
            out += ["--config", yaml.safe_dump(cfg, sort_keys=False)]
        else:
            out.append(_resolve_flag(arg, args[i - 1] if i else ""))
        i += 1
    if sources:
        try:
            validate_recipe(merged, source=" + ".join(sources))
        except RecipeError as exc:
            raise CLIError(str(exc)) from None
    return out, merged, sources


def _check_flag_import(arg: str, previous: str) -> None:
    """Refuse an import path given on the command line that the user did not allow."""
    if arg.startswith("--") and "=" in arg:
        flag, _, value = arg.partition("=")
    elif previous.startswith("--") and not arg.startswith("-"):
        flag, value = previous, arg
    else:
        return
    if flag in _CONFIG_FLAGS or flag == "--ckpt_path":
        return
    path = REGISTRY.resolve_class_path(value)
    if flag.endswith("class_path") or flag in ("--model", "--data") or looks_importable(path):
        refusal = import_refusal(path)
        if refusal is not None:
            raise CLIError(f"{flag}: {refusal}")


def _resolve_flag(arg: str, previous: str) -> str:
    _check_flag_import(arg, previous)
    for flag in ("--model", "--data", "--model.class_path", "--data.class_path"):
        if arg.startswith(flag + "="):
            return f"{flag}={REGISTRY.resolve_class_path(arg[len(flag) + 1 :])}"
    if previous in ("--model", "--data", "--model.class_path", "--data.class_path"):
        return REGISTRY.resolve_class_path(arg)
    return arg


#: The most specific line of a jsonargparse error (kept for :mod:`blindkit.recipe_check`).
_one_line = parser_line


def _has_key(config: dict[str, Any], key: str) -> bool:
    node: Any = config
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


class _Parser(LightningArgumentParser):
    def error(self, message: str, ex: Exception | None = None) -> Any:
        raise _ParseFailure(parser_line(message))


class BlindkitCLI(LightningCLI):
    """LightningCLI over any LightningModule and LightningDataModule, named by short name.

    The model may be ``blind``, ``vqvae`` or a downstream task; the data any datamodule; each
    named by registry short name or import path.

    Misspelt keys and unknown components are one-line errors naming the key.

    ``--ckpt_path`` is checked against the recipe (:mod:`blindkit.cli.resume`): the recipe
    builds the model, a checkpoint of another model class or of other sizes is refused in
    one line, and the checkpoint's hyper-parameters never choose what is imported.
    """

    _resume: ResumeCheckpoint | None = None
    _sources: list[str]
    _recipe: dict[str, Any]

    def __init__(self, args: Sequence[str] | None = None, **kwargs: Any) -> None:
        argv = list(sys.argv[1:] if args is None else args)
        kwargs.setdefault("save_config_kwargs", {"overwrite": True})
        kwargs.setdefault("parser_class", _Parser)
        kwargs.setdefault("parser_kwargs", {"parser_mode": "yaml"})
        super().__init__(
            pl.LightningModule,
            pl.LightningDataModule,
            subclass_mode_model=True,
            subclass_mode_data=True,
            auto_configure_optimizers=False,
            args=self._inline(argv),
            **kwargs,
        )

    def _inline(self, argv: list[str]) -> list[str]:
        args, self._recipe, self._sources = _preprocess(argv)
        return args

    def _where(self, key: str | None) -> str:
        """``RECIPE: `` when ``key`` is set by the recipes (not on the command line)."""
        recipe = getattr(self, "_recipe", {})
        if key and self._sources and _has_key(recipe, key):
            return " + ".join(self._sources) + ": "
        return ""

    def parse_arguments(self, parser: LightningArgumentParser, args: Any) -> None:
        """Parse, turning a parser error into one line naming the recipe and the key.

        Raises:
            CLIError: the parser's error.
        """
        try:
            super().parse_arguments(parser, args)
        except _ParseFailure as exc:
            message = str(exc).removeprefix('Parser key "config": ')
            raise CLIError(self._where(split_key(message)[1]) + message, exc) from None

    def instantiate_classes(self) -> None:
        """Build the model, data and trainer; a constructor's error is one line naming it.

        Raises:
            CLIError: the class that failed and the first line of its error.
        """
        try:
            super().instantiate_classes()
        except (SystemExit, KeyboardInterrupt):
            raise
        except Exception as exc:
            where = " + ".join(self._sources) + ": " if self._sources else ""
            raise CLIError(where + build_error(exc), exc) from None

    def _parse_ckpt_path(self) -> None:
        """Check ``--ckpt_path`` instead of parsing its hyper-parameters into the model.

        Raises:
            CLIError: the checkpoint is unreadable or was written by another model class.
        """
        subcommand = self.config.get("subcommand")
        if not subcommand:
            return
        config = self.config[subcommand]
        ckpt_path = config.get("ckpt_path")
        if not ckpt_path:
            return
        try:
            self._resume = read_resume_checkpoint(str(ckpt_path), config.get("model"))
        except CheckpointError as exc:
            where = self._where("ckpt_path")
            raise CLIError(f"{where}ckpt_path: {exc}" if where else str(exc), exc) from None

    def after_instantiate_classes(self) -> None:
        """Refuse a ``--ckpt_path`` whose weights do not fit the model the recipe built.

        Raises:
            CLIError: names the sizes or weights that differ.
        """
        super().after_instantiate_classes()
        if self.config.get("subcommand") == "fit":
            ensure_last_checkpoint(self.trainer)
        if self._resume is not None:
            try:
                check_weights(self._resume, self.model)
            except CheckpointError as exc:
                raise CLIError(str(exc)) from None

    def after_fit(self) -> None:
        """End ``blindkit fit`` by saying where the checkpoints are."""
        last = last_checkpoint_path(self.trainer)
        if last is None or not last.is_file() or not self.trainer.is_global_zero:
            return
        cb = self.trainer.checkpoint_callback
        best = getattr(cb, "best_model_path", "")
        extra = f" (best: {best})" if best and Path(best) != last else ""
        print(f"blindkit: checkpoint: {last}{extra}", file=sys.stderr)
