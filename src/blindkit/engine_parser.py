"""The LightningCLI that :mod:`blindkit.engine` parses recipes and builds components with.

:class:`RecipeCLI` is LightningCLI (``run=False``) fed by :class:`Loaded` recipes: each recipe
is handed to the parser as an object, in order, then the overrides, then command-line
arguments (whose import paths :mod:`blindkit.trust` checks first). Parser and constructor
errors become one :class:`EngineError` line naming the recipe and the key.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import lightning.pytorch as pl
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

from blindkit.checkpoint import CheckpointError
from blindkit.error_lines import build_error, parser_line, split_key
from blindkit.errors import BlindkitError
from blindkit.recipe_values import Origins, check_values
from blindkit.registry import REGISTRY
from blindkit.resume import ResumeCheckpoint, check_weights, read_resume_checkpoint
from blindkit.tasks.last_checkpoint import ensure_last_checkpoint
from blindkit.tasks.run_folder import RunConfig
from blindkit.trust import import_refusal, looks_importable

__all__ = ["CLASS_KEYS", "EngineError", "Loaded", "ParseFailure", "RecipeCLI", "RecipeParser"]

#: Keys whose string value names a component by short name or import path.
CLASS_KEYS = ("model", "data", "model.class_path", "data.class_path")


class EngineError(BlindkitError, ValueError):
    """Recipes could not be parsed or built, or a run left no checkpoint; one line."""


class ParseFailure(Exception):
    """A parser error, as one line; nested parsers' failures reach the top one as text."""


class RecipeParser(LightningArgumentParser):
    """LightningCLI's parser, raising :class:`ParseFailure` (one line) instead of exiting."""

    def error(self, message: str, ex: Exception | None = None) -> Any:
        raise ParseFailure(parser_line(message))


@dataclass(frozen=True)
class Loaded:
    """Recipes read and checked, ready for the parser.

    Attributes:
        parts: each recipe's content, in order (later ones win).
        overrides: the overrides as one nested fragment (applied after ``parts``).
        merged: ``parts`` and ``overrides`` merged (what the key checks and messages see).
        source: the recipes' names joined by ``+``, for messages.
        names: each part's name (as long as ``parts``), for the origin of a value.
    """

    parts: list[dict[str, Any]]
    overrides: dict[str, Any]
    merged: dict[str, Any]
    source: str
    names: tuple[str, ...] = ()

    def origins(self, args: Sequence[str] = ()) -> Origins:
        """Where each value came from: the parts, the overrides, then ``args`` (flags)."""
        names = [*self.names, *[self.source] * (len(self.parts) - len(self.names))]
        return Origins(
            [*self.parts, self.overrides], [*names[: len(self.parts)], "overrides"], args
        )

    def where(self, key: str | None) -> str:
        """``SOURCE: `` when ``key`` is set by the recipes or overrides, else ``""``."""
        node: Any = self.merged
        if not key or not self.source:
            return ""
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                return ""
            node = node[part]
        return f"{self.source}: "


def _check_flag_import(arg: str, previous: str) -> None:
    """Refuse an import path given on the command line that the user did not allow."""
    if arg.startswith("--") and "=" in arg:
        flag, _, value = arg.partition("=")
    elif previous.startswith("--") and not arg.startswith("-"):
        flag, value = previous, arg
    else:
        return
    if flag == "--ckpt_path":
        return
    path = REGISTRY.resolve_class_path(value)
    if flag.endswith("class_path") or flag in ("--model", "--data") or looks_importable(path):
        refusal = import_refusal(path)
        if refusal is not None:
            raise EngineError(f"{flag}: {refusal}")


def _resolve_args(args: Sequence[str]) -> list[str]:
    """Command-line arguments with ``--model blind``-style short names resolved (and trusted).

    Raises:
        EngineError: a ``--config`` among them (recipes are read by the engine, through the
            trust model; give them as recipes), or an import :mod:`blindkit.trust` refuses.
    """
    out: list[str] = []
    flags = tuple(f"--{k}" for k in CLASS_KEYS)
    for i, arg in enumerate(args):
        previous = args[i - 1] if i else ""
        flag, eq, value = arg.partition("=")
        if flag in ("--config", "-c"):
            raise EngineError(f"{flag}: give recipes as recipes, not as --config arguments")
        _check_flag_import(arg, previous)
        if eq and flag in flags:
            arg = f"{flag}={REGISTRY.resolve_class_path(value)}"
        elif previous in flags and not arg.startswith("-"):
            arg = REGISTRY.resolve_class_path(arg)
        out.append(arg)
    return out


class RecipeCLI(LightningCLI):
    """LightningCLI over any LightningModule and LightningDataModule, fed by :class:`Loaded`.

    Built with ``run=False``: it parses and builds; :func:`run` runs the stage. The stage's
    ``Trainer`` method arguments (``ckpt_path``...) are parser arguments as in LightningCLI's
    sub-commands. Misspelt keys and unknown components are one-line :class:`EngineError`
    naming the recipe and the key; a constructor's error names the class.

    ``ckpt_path`` is checked against the recipe (:mod:`blindkit.resume`): the recipe builds
    the model, a checkpoint of another model class or of other sizes is refused in one line,
    and the checkpoint's hyper-parameters never choose what is imported.
    """

    _resume: ResumeCheckpoint | None = None

    def __init__(
        self,
        loaded: Loaded,
        stage: str | None = "fit",
        args: Sequence[str] = (),
        **kwargs: Any,
    ) -> None:
        self.loaded = loaded
        self.stage = stage
        self.method_args: list[str] = []
        kwargs.setdefault("save_config_callback", RunConfig)  # config.yaml in the run's folder
        kwargs.setdefault("save_config_kwargs", {"overwrite": True})
        kwargs.setdefault("parser_class", RecipeParser)
        prog = f"blindkit {stage}" if stage else "blindkit"
        kwargs.setdefault("parser_kwargs", {"parser_mode": "yaml", "prog": prog})
        super().__init__(
            pl.LightningModule,
            pl.LightningDataModule,
            subclass_mode_model=True,
            subclass_mode_data=True,
            auto_configure_optimizers=False,
            args=_resolve_args(list(args)),
            run=False,
            **kwargs,
        )

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        """Add the stage's ``Trainer`` method arguments (``ckpt_path``...)."""
        if self.stage is not None:
            skip: set[str | int] = set(LightningCLI.subcommands()[self.stage])
            self.method_args = parser.add_method_arguments(pl.Trainer, self.stage, skip=skip)

    def parse_arguments(self, parser: LightningArgumentParser, args: Any) -> None:
        """Each recipe in order, then the overrides, then ``args`` (the command line).

        The composed configuration is then checked value by value
        (:func:`blindkit.recipe_values.check_values`), whatever wrote each value.

        Raises:
            EngineError: the parser's error, naming the recipe (or the flag) and the key.
            ValueRefused: a value out of its range, naming the key and where it came from.
        """
        try:
            cfg = None
            for part in [*self.loaded.parts, self.loaded.overrides]:
                if part:
                    cfg = parser.parse_object(part, namespace=cfg, _skip_validation=True)
            self.config = parser.parse_args(list(args), namespace=cfg)
        except ParseFailure as exc:
            message = str(exc).removeprefix('Parser key "config": ')
            key = split_key(message)[1]
            origin = self.loaded.origins(list(args)).flag(key) if key else None
            where = f"{origin}: " if origin else self.loaded.where(key)
            raise EngineError(where + message) from exc
        check_values(self.config.as_dict(), self.loaded.origins(list(args)))

    def _parse_ckpt_path(self) -> None:
        """Check ``ckpt_path`` instead of parsing its hyper-parameters into the model.

        Raises:
            EngineError: the checkpoint is unreadable or was written by another model class.
        """
        ckpt_path = self.config.get("ckpt_path")
        if not ckpt_path:
            return
        try:
            self._resume = read_resume_checkpoint(str(ckpt_path), self.config.get("model"))
        except CheckpointError as exc:
            where = self.loaded.where("ckpt_path")
            raise EngineError(f"{where}ckpt_path: {exc}" if where else str(exc)) from exc

    def instantiate_classes(self) -> None:
        """Build the model, data and trainer; a constructor's error is one line naming it.

        Raises:
            EngineError: the class that failed and the first line of its error.
        """
        try:
            super().instantiate_classes()
        except (SystemExit, KeyboardInterrupt, BlindkitError):
            raise
        except Exception as exc:
            where = f"{self.loaded.source}: " if self.loaded.source else ""
            raise EngineError(where + build_error(exc)) from exc

    def after_instantiate_classes(self) -> None:
        """Keep a ``last.ckpt`` on every stop (fit); refuse weights that do not fit the model.

        Raises:
            EngineError: names the sizes or weights that differ.
        """
        super().after_instantiate_classes()
        if self.stage == "fit":
            ensure_last_checkpoint(self.trainer)
        if self._resume is not None:
            try:
                check_weights(self._resume, self.model)
            except CheckpointError as exc:
                raise EngineError(str(exc)) from exc
