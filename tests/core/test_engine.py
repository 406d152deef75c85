"""blindkit.engine: recipes + overrides -> (model, datamodule, trainer), and the runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import pytest

from blindkit import engine
from blindkit.checkpoint import load_checkpoint
from blindkit.recipe import RecipeError
from blindkit.tasks import BlindTask, VQVAETask

TINY = "experiments/tiny_blind"


def _quick(root: Path, **more: Any) -> dict[str, Any]:
    return {
        "trainer.default_root_dir": str(root),
        "trainer.max_steps": 2,
        "trainer.limit_val_batches": 0,
        **more,
    }


def test_recipes_and_overrides_become_the_objects(tmp_path: Path) -> None:
    later = {"data": {"init_args": {"val_length": 4}}}  # a mapping recipe, merged after
    built = engine.build(
        [TINY, later],
        {"trainer.max_steps": 3, "data.init_args.batch_size": 2, "seed_everything": 5},
        save_config=False,
    )
    assert isinstance(built.model, BlindTask)
    assert isinstance(built.datamodule, pl.LightningDataModule)
    assert built.cli is not None
    data = built.cli.config["data"]["init_args"]  # what the datamodule was built with
    assert data["batch_size"] == 2 and data["val_length"] == 4
    assert data["train_length"] == 32  # the recipe's, untouched
    assert built.trainer.max_steps == 3 and built.stage == "fit"
    assert built.cli.config["seed_everything"] == 5
    assert later == {"data": {"init_args": {"val_length": 4}}}  # the caller's mapping, unchanged


def test_a_new_model_class_keeps_the_recipes_network(tmp_path: Path) -> None:
    """``{"model": "vqvae"}`` is ``--model vqvae``: the baseline with the recipe's network."""
    blind = engine.build([TINY], save_config=False)
    plain = engine.build([TINY], {"model": "vqvae"}, save_config=False)
    assert isinstance(plain.model, VQVAETask) and not isinstance(plain.model, BlindTask)
    assert plain.model.net.config == blind.model.net.config
    assert plain.model.net.config["channels"] == 32


def test_command_line_arguments_win_over_overrides(tmp_path: Path) -> None:
    built = engine.build(
        [TINY], {"trainer.max_steps": 3}, args=["--trainer.max_steps", "7"], save_config=False
    )
    assert built.trainer.max_steps == 7


@pytest.mark.parametrize(
    ("key", "message"),
    [
        (
            "trainer.max_stepz",
            f"{TINY} + overrides: unknown key 'trainer.max_stepz' for lightning.pytorch.Trainer "
            "(did you mean 'max_steps'?)",
        ),
        (
            "data.init_args.batch_sise",
            f"{TINY} + overrides: unknown key 'data.init_args.batch_sise' for blindkit.data.",
        ),
    ],
)
def test_a_misspelt_override_is_the_recipes_one_line_error(key: str, message: str) -> None:
    with pytest.raises(RecipeError) as info:
        engine.build([TINY], {key: 4}, save_config=False)
    text = str(info.value)
    assert "\n" not in text and text.startswith(message), text


def test_a_bad_value_on_the_command_line_is_one_line_naming_the_key() -> None:
    with pytest.raises(engine.EngineError) as info:
        engine.build([TINY], args=["--trainer.max_steps", "many"], save_config=False)
    text = str(info.value)
    assert "\n" not in text and "trainer.max_steps" in text, text


def test_overrides_and_mapping_recipes_go_through_the_trust_model() -> None:
    with pytest.raises(RecipeError, match=r"overrides: model.class_path: 'os.system' is not"):
        engine.build([TINY], {"model": "os.system"})
    with pytest.raises(RecipeError, match=r"recipe\[1\]: data.class_path: 'os.system' is not"):
        engine.build([TINY, {"data": {"class_path": "os.system"}}])
    with pytest.raises(engine.EngineError, match=r"--model: 'os.system' is not imported"):
        engine.build([TINY], args=["--model", "os.system"])
    with pytest.raises(engine.EngineError, match=r"--config: give recipes as recipes"):
        engine.build([], args=["--config", TINY])  # would skip load_recipe's checks


def test_recipes_reach_the_parser_as_objects(monkeypatch: pytest.MonkeyPatch) -> None:
    """Nothing is handed to ``--config`` as YAML text (or a file) to be read back."""
    import jsonargparse

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("a recipe went through --config")

    monkeypatch.setattr(jsonargparse.ActionConfigFile, "apply_config", staticmethod(refuse))
    monkeypatch.setattr(jsonargparse.ArgumentParser, "parse_string", refuse)
    built = engine.build([TINY], {"trainer.max_steps": 1}, save_config=False)
    assert built.trainer.max_steps == 1


def test_fit_returns_a_checkpoint_that_exists(tmp_path: Path) -> None:
    ckpt = engine.fit([TINY], _quick(tmp_path), save_config=False)
    assert ckpt.is_file() and ckpt.name == "last.ckpt" and tmp_path in ckpt.parents
    assert load_checkpoint(ckpt)["global_step"] == 2


def test_validate_runs_on_a_checkpoint_and_refuses_another_models(tmp_path: Path) -> None:
    ckpt = engine.fit([TINY], _quick(tmp_path / "blind"), save_config=False)
    built = engine.build(
        [TINY],
        {"ckpt_path": str(ckpt), "trainer.default_root_dir": str(tmp_path / "v")},
        stage="validate",
        save_config=False,
    )
    result = engine.run(built)
    assert result.stage == "validate" and result.checkpoint == ckpt
    assert "val/loss" in result.output[0]
    with pytest.raises(engine.EngineError) as info:
        engine.build([TINY], {"model": "vqvae", "ckpt_path": str(ckpt)}, stage="validate")
    assert "\n" not in str(info.value) and "BlindTask" in str(info.value)


def test_one_section_alone(tmp_path: Path) -> None:
    dm = engine.build_datamodule([TINY], {"data.init_args.batch_size": 3})
    assert isinstance(dm, pl.LightningDataModule)
    dm.setup("fit")
    assert next(iter(dm.train_dataloader()))["image"].shape[0] == 3
    trainer = engine.build_trainer([TINY], {"trainer.default_root_dir": str(tmp_path)})
    assert trainer.max_steps == 4 and trainer.default_root_dir == str(tmp_path)
    with pytest.raises(RecipeError, match=r"trainer/cpu: needs a 'data' section"):
        engine.build_datamodule(["trainer/cpu"])
