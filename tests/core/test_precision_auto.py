"""``precision: auto`` resolves per machine; bf16 on a CPU that emulates it warns once."""

import warnings

import pytest

import blindkit.precision as precision
from blindkit.engine import build_trainer, load
from blindkit.precision import resolve_precision, resolve_trainer_precision


@pytest.fixture(params=[True, False], ids=["native-bf16", "emulated-bf16"])
def cpu_bf16(request, monkeypatch):
    monkeypatch.setattr(precision, "_cpu_bf16", lambda: request.param)
    return request.param


def test_auto_picks_bf16_only_where_the_cpu_has_it(cpu_bf16):
    expect = "bf16-mixed" if cpu_bf16 else "32-true"
    assert resolve_precision("auto", "cpu") == expect
    assert resolve_precision("16-mixed", "cpu") == "16-mixed"  # anything else as given


def test_shipped_cpu_recipe_is_auto_and_the_engine_resolves_it(cpu_bf16):
    loaded = load(["trainer/cpu"])
    assert loaded.parts[0]["trainer"]["precision"] == ("bf16-mixed" if cpu_bf16 else "32-true")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        trainer = build_trainer(["trainer/cpu"], {"trainer.logger": False})
    assert not [w for w in seen if "bf16" in str(w.message)]  # auto never warns
    assert trainer.precision == ("bf16-mixed" if cpu_bf16 else "32-true")


def test_explicit_bf16_on_an_emulating_cpu_warns_naming_the_fix(monkeypatch):
    monkeypatch.setattr(precision, "_cpu_bf16", lambda: False)
    with pytest.warns(
        UserWarning, match=r"precision bf16-mixed on a CPU without native bf16.*auto"
    ):
        trainer = build_trainer(
            ["trainer/cpu"], {"trainer.precision": "bf16-mixed", "trainer.logger": False}
        )
    assert trainer.precision == "bf16-mixed"  # what the user wrote is kept


def test_only_the_precision_that_wins_is_checked(monkeypatch):
    monkeypatch.setattr(precision, "_cpu_bf16", lambda: False)
    parts = [
        {"trainer": {"accelerator": "cpu", "precision": "bf16-mixed"}},
        {"trainer": {"precision": "auto"}},
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out, args = resolve_trainer_precision(parts, ["--trainer.precision", "auto"])
    assert out[0]["trainer"]["precision"] == "bf16-mixed"  # overridden later: no warning
    assert out[1]["trainer"]["precision"] == "32-true" and args == [
        "--trainer.precision",
        "32-true",
    ]
    assert parts[1]["trainer"]["precision"] == "auto"  # the caller's recipe is not modified
    _, args = resolve_trainer_precision(parts, ["--trainer.precision=auto"])
    assert args == ["--trainer.precision=32-true"]
    with pytest.warns(UserWarning, match="my recipe: precision bf16-true"):
        resolve_trainer_precision(parts, ["--trainer.precision=bf16-true"], where="my recipe")


def test_gpu_accelerator_asks_cuda_not_the_cpu(monkeypatch):
    monkeypatch.setattr(precision, "_cpu_bf16", lambda: True)
    monkeypatch.setattr(precision.torch.cuda, "is_available", lambda: False)
    assert resolve_precision("auto", "gpu") == "32-true"  # no CUDA: not the CPU's answer
    assert resolve_precision("auto", "auto") == "bf16-mixed"  # auto without CUDA is the CPU
