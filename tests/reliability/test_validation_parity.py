"""One validation for flags and recipes: the same bad value is refused wherever it was written.

Every key of :data:`CASES` (one or more per rule family of ``blindkit.recipe_values.RULES``) is
given once as a command-line flag of ``blindkit fit`` and once in a recipe (``fit`` and
``recipe validate``): each exits 2 with one line naming the key and where the value came from
(``(from --KEY)``, ``(from FILE)``), before anything trains (no checkpoint folder is made), and
no input changes. Boundary values that are valid (``max_steps: -1`` is Lightning's "no limit")
pass.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from reliability_helpers import TINY_RECIPE, Untouched, one_line_error, run, smooth

ADAM = "{class_path: torch.optim.Adam, init_args: {lr: 0.001}}"


def _nest(key: str, value: str) -> str:
    """``a.b.c`` and ``V`` -> the YAML ``a: {b: {c: V}}`` (an optimizer gets its class)."""
    parts = key.split(".")
    if parts[:3] == ["model", "init_args", "optimizer"]:
        inner = f"{{class_path: torch.optim.Adam, init_args: {{{parts[-1]}: {value}}}}}"
        return f"model: {{init_args: {{optimizer: {inner}}}}}\n"
    text = value
    for part in reversed(parts[1:]):
        text = f"{{{part}: {text}}}"
    return f"{parts[0]}: {text}\n"


#: key -> (bad value as a flag, bad value in YAML).
CASES: dict[str, tuple[str, str]] = {
    "model.init_args.omega": ("-1", "-1"),
    "model.init_args.gamma_q": ("-2", "-2"),
    "model.init_args.gamma_o": ("-0.5", ".inf"),
    "model.init_args.gradient_clip_norm": ("-1", ".nan"),
    "model.init_args.omega_warmup": ("1.5", "1.5"),
    "model.init_args.net.init_args.decay": ("1.0", "0"),
    "model.init_args.net.init_args.num_codes": ("0", "-3"),
    "model.init_args.net.init_args.channels": ("-4", "0"),
    "model.init_args.optimizer.init_args.lr": ("-0.1", ".nan"),
    "model.init_args.optimizer.init_args.weight_decay": ("-1", "-.inf"),
    "model.init_args.optimizer.init_args.betas": ("[0.9,1.5]", "[0.9, 1.5]"),
    "trainer.max_steps": ("-5", "-5"),
    "trainer.max_epochs": ("-2", "-3"),
    "trainer.val_check_interval": ("0", "1.5"),
    "trainer.limit_val_batches": ("-1", "1.5"),
    "trainer.gradient_clip_val": ("-1", ".nan"),
    "trainer.accumulate_grad_batches": ("0", "0"),
    "seed_everything": ("4294967296", "100000000000000000000000"),
    "data.init_args.batch_size": ("0", "0"),
    "data.init_args.num_workers": ("-1", "-1"),
    "data.init_args.size": ("12", "36"),
}


def _flags(key: str, value: str) -> list[str]:
    if ".optimizer." in key:
        return ["--model.init_args.optimizer", "torch.optim.Adam", f"--{key}", value]
    return [f"--{key}", value]


def _fit(tmp_path: Path, *args: str | Path) -> list[str | Path]:
    return ["fit", *args, "--trainer.default_root_dir", tmp_path / "out"]


def _nothing_trained(tmp_path: Path) -> None:
    assert not (tmp_path / "out").exists()
    assert not list(tmp_path.rglob("*.ckpt"))


def _recipe(tmp_path: Path, body: str, name: str = "bad.yaml") -> Path:
    path = tmp_path / name
    path.write_text(f"blindkit_recipe: 1\ncompose: [{TINY_RECIPE}]\n{body}")
    return path


@pytest.mark.parametrize("key", list(CASES))
def test_a_bad_flag_is_refused_before_training(key: str, tmp_path: Path) -> None:
    res = run(*_fit(tmp_path, "--config", TINY_RECIPE, *_flags(key, CASES[key][0])))
    line = one_line_error(res, f"--{key}")
    assert f"(from --{key})" in line, line
    _nothing_trained(tmp_path)


@pytest.mark.parametrize("key", list(CASES))
def test_the_same_value_in_a_recipe_is_refused_by_fit(key: str, tmp_path: Path) -> None:
    path = _recipe(tmp_path, _nest(key, CASES[key][1]))
    keep = Untouched(path)
    res = run(*_fit(tmp_path, "--config", path))
    line = one_line_error(res, path, key)
    assert f"(from {path})" in line, line
    _nothing_trained(tmp_path)
    keep.check()


@pytest.mark.parametrize("key", list(CASES))
def test_recipe_validate_refuses_it(key: str, tmp_path: Path) -> None:
    path = _recipe(tmp_path, _nest(key, CASES[key][1]))
    keep = Untouched(path)
    res = run("recipe", "validate", path)
    line = one_line_error(res, path, key)
    assert f"(from {path})" in line and not res.out.startswith("ok"), line
    keep.check()


#: Valid values at the edge of their range: key -> YAML value.
BOUNDARY = {
    "trainer.max_steps": "-1",
    "trainer.max_epochs": "-1",
    "model.init_args.omega": "0",
    "seed_everything": "4294967295",
    "trainer.limit_val_batches": "0",
    "trainer.val_check_interval": "1.0",
    "model.init_args.net.init_args.decay": "0.5",
}


@pytest.mark.parametrize("key", list(BOUNDARY))
def test_a_valid_boundary_value_passes(key: str, tmp_path: Path) -> None:
    path = _recipe(tmp_path, _nest(key, BOUNDARY[key]))
    res = run("recipe", "validate", path)
    assert res.code == 0 and res.out.startswith("ok:"), res.err


def test_a_flag_overrides_a_bad_recipe_value(tmp_path: Path) -> None:
    """The composed configuration is checked: a flag that fixes the recipe's value trains."""
    path = _recipe(tmp_path, _nest("model.init_args.omega", "-1"))
    keep = Untouched(path)
    res = run(
        *_fit(tmp_path, "--config", path, "--model.init_args.omega", "0.5"),
        *("--trainer.max_steps", "1", "--trainer.limit_val_batches", "0"),
    )
    assert res.code == 0 and "Traceback" not in res.err, res.err[-2000:]
    keep.check()


def test_combined_recipes_name_the_one_that_set_the_value(tmp_path: Path) -> None:
    good = _recipe(tmp_path, _nest("model.init_args.omega", "0.2"), "good.yaml")
    bad = tmp_path / "late.yaml"
    bad.write_text("blindkit_recipe: 1\n" + _nest("trainer.max_steps", "-7"))
    keep = Untouched(good, bad)
    res = run("recipe", "validate", "--combine", good, bad)
    line = one_line_error(res, bad, "trainer.max_steps")
    assert f"(from {bad})" in line and f"(from {good})" not in line, line
    keep.check()


#: Non-finite, negative and overflowing values, one family each: key -> YAML value.
NON_FINITE = {
    "loss-nan": ("model.init_args.omega", ".nan"),
    "loss-inf": ("model.init_args.gamma_q", ".inf"),
    "lr-inf": ("model.init_args.optimizer.init_args.lr", ".inf"),
    "lr-negative": ("model.init_args.optimizer.init_args.lr", "-0.001"),
    "eps-nan": ("model.init_args.optimizer.init_args.eps", ".nan"),
    "trainer-inf": ("trainer.gradient_clip_val", ".inf"),
    "data-nan": ("data.init_args.batch_size", ".nan"),
    "seed-negative": ("seed_everything", "-1"),
    "seed-float": ("seed_everything", "1.0e+23"),
    "ema-decay-one": ("model.init_args.net.init_args.decay", "1.0"),
}


@pytest.mark.parametrize("name", list(NON_FINITE))
def test_non_finite_and_overflowing_values(name: str, tmp_path: Path) -> None:
    key, value = NON_FINITE[name]
    path = _recipe(tmp_path, _nest(key, value))
    res = run("recipe", "validate", path)
    one_line_error(res, path, key.split(".")[-1])


@pytest.mark.parametrize("value", ["1e23", "100000000000000000000000", "-3"])
def test_seed_everything_flag(value: str, tmp_path: Path) -> None:
    res = run(*_fit(tmp_path, "--config", TINY_RECIPE, "--seed_everything", value))
    one_line_error(res, "seed_everything")
    assert "Overflow" not in res.err
    _nothing_trained(tmp_path)


@pytest.mark.parametrize("command", ["preview", "evaluate"])
def test_data_commands_check_values(command: str, ckpt: Path, tmp_path: Path) -> None:
    path = _recipe(tmp_path, _nest("data.init_args.batch_size", "0"))
    keep = Untouched(path, ckpt)
    if command == "preview":
        res = run("data", "preview", "--config", path, "--out", tmp_path / "p.png")
    else:
        argv = ("evaluate", "--ckpt", ckpt, "--config", path, "--out", tmp_path / "ev")
        res = run(*argv, "--no-progress")
    one_line_error(res, path, "batch_size")
    assert not (tmp_path / "p.png").exists() and not (tmp_path / "ev").exists()
    keep.check()


def _mask_folder(tmp_path: Path, on: bool) -> Path:
    img, msk = tmp_path / "img", tmp_path / "msk"
    img.mkdir()
    msk.mkdir()
    for i in range(3):
        cv2.imwrite(str(img / f"{i}.png"), smooth(32, 32, i))
        mask = np.zeros((32, 32), np.uint8)
        if on and i == 2:
            mask[8:20, 8:20] = 255
        cv2.imwrite(str(msk / f"{i}_car.png"), mask)
    path = tmp_path / "masks.yaml"
    path.write_text(
        "blindkit_recipe: 1\ndata:\n  class_path: blind-pairs\n  init_args:\n"
        f"    sources: [{{class_path: mask-folder, init_args: {{image_dir: {img}, mask_dir: {msk}}}}}]\n"
        "    class_set: {class_path: classes, init_args: {names: [car]}}\n"
        "    image_size: 32\n"
    )
    return path


@pytest.mark.parametrize("on", [False, True], ids=["all-zero", "one-marked"])
def test_a_mask_folder_of_empty_masks(on: bool, tmp_path: Path) -> None:
    path = _mask_folder(tmp_path, on)
    keep = Untouched(tmp_path)
    res = run("recipe", "validate", path)
    if on:  # one mask marks an object: the others may be empty
        assert res.code == 0 and res.out.startswith("ok:"), res.err
    else:
        line = one_line_error(res, path, "mask_dir")
        assert "all zero" in line, line
    keep.check()


def test_background_sources_naming_no_source(tmp_path: Path) -> None:
    path = _mask_folder(tmp_path, True)
    path.write_text(path.read_text() + "    background_sources: [nosuch]\n")
    keep = Untouched(tmp_path)
    res = run("recipe", "validate", path)
    one_line_error(res, path, "background_sources", "nosuch")
    keep.check()
