"""The one way from recipes to a run: recipes + overrides -> (model, datamodule, trainer).

Every command that builds components from recipes goes through this module: ``blindkit fit |
validate | test | predict``, ``blindkit recipe validate``, ``blindkit evaluate --config``,
``blindkit data preview | overlay-set --config`` and the experiments.

1. :func:`load` reads the recipes (files, shipped names or mappings) with
   :func:`blindkit.recipe.load_recipe` (safe YAML, version, ``compose``, short names and the
   :mod:`blindkit.trust` import check), adds the overrides and checks the keys of the merge
   against the constructors (:func:`blindkit.recipe.validate_recipe`): a misspelt key is one
   line naming the recipe and the key, before anything is imported or built.
2. :func:`build` hands each recipe, in order, to LightningCLI's parser as an object (nothing is
   written to YAML and read back), then the overrides, then command-line arguments, and
   builds the components with LightningCLI (:class:`RecipeCLI`); :func:`build_datamodule`
   and :func:`build_trainer` build one section with the same parser rules.
3. :func:`run` runs the stage (``trainer.fit`` ...) and returns its checkpoint.

Overrides are dotted keys, as on the command line: ``{"trainer.max_steps": 4, "model":
"vqvae", "data.init_args.batch_size": 2}``. A new ``class_path`` keeps the earlier init
arguments the new class accepts (LightningCLI's rule), so ``{"model": "vqvae"}`` trains the
non-blind baseline with the recipe's network.

Example:
    >>> import tempfile
    >>> from blindkit import engine
    >>> out = tempfile.mkdtemp()
    >>> built = engine.build(
    ...     ["experiments/tiny_blind"],
    ...     {"trainer.max_steps": 1, "trainer.default_root_dir": out, "trainer.limit_val_batches": 0},
    ...     save_config=False,
    ... )
    >>> engine.run(built).checkpoint.name
    'last.ckpt'
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lightning.pytorch as pl

from blindkit.allocator import retain_freed_memory
from blindkit.engine_parser import (
    CLASS_KEYS,
    EngineError,
    Loaded,
    ParseFailure,
    RecipeCLI,
    RecipeParser,
)
from blindkit.error_lines import build_error
from blindkit.errors import BlindkitError
from blindkit.precision import resolve_trainer_precision, warn_if_emulated
from blindkit.recipe import (
    RecipeError,
    check_imports,
    load_recipe,
    merge,
    resolve_short_names,
    validate_recipe,
)
from blindkit.recipe_values import check_values
from blindkit.registry import REGISTRY
from blindkit.tasks.last_checkpoint import TrainingStopped, last_checkpoint_path, stopped_by
from blindkit.tasks.run_folder import checkpoints, prepare_fit

__all__ = [
    "STAGES",
    "Built",
    "EngineError",
    "Loaded",
    "RecipeCLI",
    "Result",
    "TrainingStopped",
    "build",
    "build_datamodule",
    "build_trainer",
    "fit",
    "load",
    "run",
]

#: The stages :func:`run` runs (the ``Trainer`` methods of the same names).
STAGES = ("fit", "validate", "test", "predict")

#: Recipes: file paths, shipped recipe names, or mappings (a recipe's sections, as a file holds
#: them without ``blindkit_recipe`` and ``compose``; short names resolved, imports checked).
Recipes = Sequence["str | Path | Mapping[str, Any]"]


def _name(recipe: str | Path | Mapping[str, Any], i: int) -> str:
    return f"recipe[{i}]" if isinstance(recipe, Mapping) else str(recipe)


def _nest(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``{"a.b": 1}`` -> ``{"a": {"b": 1}}``; a component named by a string gets its class path."""
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        if key in CLASS_KEYS and isinstance(value, str):
            key, value = (
                key.removesuffix(".class_path"),
                {"class_path": REGISTRY.resolve_class_path(value)},
            )
        *parents, last = key.split(".")
        node = out
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise EngineError(f"override {key!r}: {p!r} is given a value and keys")
        node[last] = merge(node[last], value) if isinstance(node.get(last), dict) else value
    return out


def load(
    recipes: Recipes, overrides: Mapping[str, Any] | None = None, notes: list[str] | None = None
) -> Loaded:
    """Read recipes and overrides and check their keys, before anything is built.

    Args:
        recipes: files, shipped names (``"quickstart"``) or mappings, merged in order.
        overrides: dotted keys (``"trainer.max_steps"``) and their values, applied last.
        notes: receives what the key check could not check (see
            :func:`~blindkit.recipe.validate_recipe`).

    Raises:
        RecipeError: one line naming the recipe and the key (a misspelt key, an unknown
            component, an import that :mod:`blindkit.trust` does not allow).
    """
    parts: list[dict[str, Any]] = []
    names: list[str] = []
    for i, recipe in enumerate(recipes):
        name = _name(recipe, i)
        if isinstance(recipe, Mapping):
            check_imports(recipe, name)
            parts.append(resolve_short_names(dict(recipe)))
        else:
            parts.append(load_recipe(recipe))
        names.append(name)
    nested: dict[str, Any] = {}
    if overrides:
        nested = resolve_short_names(_nest(overrides))
        check_imports(nested, "overrides")
        names.append("overrides")
    *parts, nested = resolve_trainer_precision([*parts, nested], warn=False)[0]
    merged: dict[str, Any] = {}
    for part in [*parts, nested]:
        merged = merge(merged, part)
    source = " + ".join(names)
    validate_recipe(merged, source=source or "recipe", notes=notes)
    return Loaded(parts, nested, merged, source, tuple(names[: len(parts)]))


@dataclass
class Built:
    """The components a recipe describes, ready for :func:`run`.

    Attributes:
        model: the LightningModule.
        datamodule: the LightningDataModule (``None`` when the recipe has no ``data``).
        trainer: the Trainer.
        stage: the stage it was built for (``fit``, ``validate``, ``test``, ``predict``).
        kwargs: the stage's ``Trainer`` method arguments (``ckpt_path``...) as parsed.
        cli: the LightningCLI that parsed and built them (its ``config`` is the full config).
    """

    model: pl.LightningModule
    datamodule: pl.LightningDataModule | None
    trainer: pl.Trainer
    stage: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    cli: RecipeCLI | None = None


@dataclass
class Result:
    """What :func:`run` returns.

    Attributes:
        stage: the stage that ran.
        checkpoint: ``fit``: the last checkpoint written (``…/checkpoints/last.ckpt``;
            ``None`` when the trainer does not checkpoint: ``enable_checkpointing: false``);
            other stages: the checkpoint their weights came from (``None``: the recipe's).
        output: what the ``Trainer`` method returned (metrics of ``validate``/``test``,
            predictions of ``predict``, ``None`` for ``fit``).
    """

    stage: str
    checkpoint: Path | None
    output: Any = None


def build(
    recipes: Recipes,
    overrides: Mapping[str, Any] | None = None,
    *,
    args: Sequence[str] = (),
    stage: str = "fit",
    save_config: bool = True,
    **cli_kwargs: Any,
) -> Built:
    """Recipes + overrides (+ command-line ``args``) -> model, datamodule and trainer.

    Args:
        recipes: files, shipped names or mappings, merged in order (as ``--config A --config B``).
        overrides: dotted keys applied after the recipes (``{"seed_everything": 0}``).
        args: command-line arguments applied last (``["--trainer.max_steps", "4"]``).
        stage: one of :data:`STAGES`; its ``Trainer`` method arguments (``ckpt_path``) are keys.
        save_config: write ``config.yaml`` into the log folder, as ``blindkit fit`` does.
        cli_kwargs: more :class:`~lightning.pytorch.cli.LightningCLI` arguments
            (``trainer_defaults``, ``seed_everything_default``...).

    Raises:
        RecipeError: a key check failed (see :func:`load`).
        EngineError: the parser or a constructor refused the config; one line.
    """
    if stage not in STAGES:
        raise EngineError(f"unknown stage {stage!r}; stages: {', '.join(STAGES)}")
    if not save_config:
        cli_kwargs["save_config_callback"] = None
    loaded = load(recipes, overrides)
    args = resolve_trainer_precision([*loaded.parts, loaded.overrides], args, loaded.source)[1]
    cli = RecipeCLI(loaded, stage, args, **cli_kwargs)
    init = cli.config_init
    kwargs = {k: init[k] for k in cli.method_args if k in init}
    return Built(cli.model, cli.datamodule, cli.trainer, stage, kwargs, cli)


def run(built: Built) -> Result:
    """Run ``built.stage`` on the components; ``fit`` returns its last checkpoint.

    ``fit`` writes its checkpoints atomically (:mod:`blindkit.tasks.atomic_checkpoint`), in a
    run folder of its own when ``default_root_dir`` holds an earlier run
    (:mod:`blindkit.tasks.run_folder`), and resumes from ``ckpt_path`` at the right place for
    the new limits (:mod:`blindkit.tasks.resume_point`).

    Raises:
        TrainingStopped: a signal (``SIGTERM``, ``SIGINT``) stopped ``fit`` after a step; it
            names the checkpoint that holds the step.
        EngineError: ``fit`` ended without writing a checkpoint although it checkpoints.
        blindkit.files.FileError: a checkpoint could not be written (a full disk); the
            previous checkpoint is left as it was.
    """
    retain_freed_memory()  # training steps reuse freed pages (blindkit.allocator)
    kwargs = dict(built.kwargs)
    if built.datamodule is not None:
        kwargs["datamodule"] = built.datamodule
    if built.stage == "fit":
        prepare_fit(built.trainer)
    try:
        output = getattr(built.trainer, built.stage)(built.model, **kwargs)
    except SystemExit as exc:  # SIGTERMException, or Lightning's exit after a KeyboardInterrupt
        name = stopped_by(built.trainer) if built.stage == "fit" else None
        if name is None and built.stage == "fit" and isinstance(exc.__context__, KeyboardInterrupt):
            name = "SIGINT"  # Ctrl-C before the first step, or a KeyboardInterrupt raised in code
        if name is None:
            raise
        raise TrainingStopped(name, built.trainer.global_step, _written(built.trainer)) from exc
    if built.stage != "fit":
        ckpt = built.kwargs.get("ckpt_path")
        return Result(built.stage, None if ckpt is None else Path(ckpt), output)
    if not checkpoints(built.trainer):
        return Result("fit", None, output)  # the user turned checkpointing off
    last = _written(built.trainer)
    if last is None:
        raise EngineError(
            f"training ended at step {built.trainer.global_step} without a checkpoint "
            "(no training batches?)"
        )
    return Result("fit", last, output)


def _written(trainer: pl.Trainer) -> Path | None:
    """The checkpoint ``fit`` left: ``last.ckpt``, else the best one (``None``: none)."""
    last = last_checkpoint_path(trainer)
    if last is not None and last.is_file():
        return last
    best = getattr(trainer.checkpoint_callback, "best_model_path", "")
    return Path(best) if best and Path(best).is_file() else None


def fit(recipes: Recipes, overrides: Mapping[str, Any] | None = None, **kwargs: Any) -> Path:
    """:func:`build` for ``fit``, :func:`run`; returns the last checkpoint's path.

    Raises:
        RecipeError: see :func:`load`.
        EngineError: see :func:`build` and :func:`run`; also a recipe that turns
            checkpointing off (``trainer.enable_checkpointing: false``): this needs one.
        TrainingStopped: see :func:`run`.
    """
    result = run(build(recipes, overrides, stage="fit", **kwargs))
    if result.checkpoint is None:
        raise EngineError(
            "trainer.enable_checkpointing: false, but this run needs the checkpoint it trains "
            "(turn checkpointing on)"
        )
    return result.checkpoint


def _section(
    recipes: Recipes, section: str, overrides: Mapping[str, Any] | None, parser: RecipeParser
) -> Any:
    """One section of the recipes, parsed with ``parser`` and built."""
    loaded = load(recipes, overrides)
    where = loaded.source or "recipe"
    parts = [{section: p[section]} for p in [*loaded.parts, loaded.overrides] if section in p]
    if section == "data" and not isinstance(loaded.merged.get("data"), dict):
        raise RecipeError(f"{where}: needs a 'data' section with a class_path")
    try:
        cfg = None
        for part in parts:
            cfg = parser.parse_object(part, namespace=cfg, _skip_validation=True)
        cfg = parser.parse_object({}, namespace=cfg)
        check_values(cfg.as_dict(), loaded.origins())
        return parser.instantiate_classes(cfg)[section]
    except ParseFailure as exc:
        raise RecipeError(f"{where}: {section}: {exc}") from exc
    except (SystemExit, KeyboardInterrupt, BlindkitError):
        raise
    except Exception as exc:  # a constructor's error: one line naming the class
        raise RecipeError(f"{where}: {section}: {build_error(exc)}") from exc


def build_datamodule(
    recipes: Recipes, overrides: Mapping[str, Any] | None = None
) -> pl.LightningDataModule:
    """Only the ``data`` of the recipes (``blindkit data``, ``evaluate --config``...).

    Args:
        recipes: files, shipped names or mappings, merged in order.
        overrides: dotted keys (``{"data.init_args.verify_images": True}``).

    Raises:
        RecipeError: no recipe has a ``data`` section, or it does not parse or build.
    """
    parser = RecipeParser(exit_on_error=False)
    parser.add_lightning_class_args(pl.LightningDataModule, "data", subclass_mode=True)
    data = _section(recipes, "data", overrides, parser)
    if not isinstance(data, pl.LightningDataModule):
        raise RecipeError(f"{' + '.join(map(str, recipes))}: data is not a LightningDataModule")
    return data


def build_trainer(recipes: Recipes, overrides: Mapping[str, Any] | None = None) -> pl.Trainer:
    """Only the ``trainer`` of the recipes (a Trainer for loaders built in Python).

    Raises:
        RecipeError: a trainer key does not parse, or the Trainer refuses it.
    """
    parser = RecipeParser(exit_on_error=False)
    parser.add_lightning_class_args(pl.Trainer, "trainer")
    kwargs = dict(_section(recipes, "trainer", overrides, parser))
    warn_if_emulated(kwargs.get("precision"), kwargs.get("accelerator"), "trainer")
    return pl.Trainer(**kwargs)
