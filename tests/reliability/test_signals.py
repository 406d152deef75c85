"""SIGTERM and Ctrl-C during ``blindkit fit`` (issue 29): ``last.ckpt`` saved, one line saying
how to resume, exit 143 / 130 (never 0, never a death by signal), and the resumed run ends on
the weights of an uninterrupted one, bit for bit.

The signal needs a real process: ``blindkit fit`` runs under :class:`subprocess.Popen`, and the
signal is sent once its first checkpoint folder appears (training is under way).
"""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch
from reliability_helpers import TINY_RECIPE, Untouched, run

from blindkit import engine
from blindkit.cli.lightning import resume_command

# 32 training images in batches of 8: 4 steps an epoch, 24 steps in all.
ARGS = ["fit", "--config", TINY_RECIPE, "--trainer.max_steps", "24"]
ARGS += ["--trainer.limit_val_batches", "0"]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("whole")
    res = run(*ARGS, "--trainer.default_root_dir", root)
    assert res.code == 0, res.err[-2000:]
    return root / "checkpoints" / "last.ckpt"


def _stop(root: Path, signum: int) -> tuple[int, str]:
    """Run ``blindkit fit`` into ``root``, send ``signum`` once it trains; (status, stderr)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONIOENCODING": "utf-8"}
    cmd = [sys.executable, "-m", "blindkit", *ARGS, "--trainer.default_root_dir", str(root)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    deadline = time.monotonic() + 120
    while not (root / "checkpoints").exists() and proc.poll() is None:
        assert time.monotonic() < deadline, "fit never started training"
        time.sleep(0.02)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err.decode("utf-8", "backslashreplace")


@pytest.mark.parametrize(
    ("signum", "status"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)], ids=["SIGTERM", "SIGINT"]
)
def test_a_signal_saves_last_ckpt_says_how_to_resume_and_resumes_bit_identically(
    tmp_path: Path, uninterrupted: Path, signum: int, status: int
) -> None:
    root = tmp_path / "run"
    code, err = _stop(root, signum)
    assert code >= 0, f"killed by signal {-code}: {err[-2000:]}"
    assert code == status, err[-2000:]
    assert "Traceback" not in err and "error:" not in err
    last = root / "checkpoints" / "last.ckpt"
    stopped_at = torch.load(last, weights_only=True)["global_step"]
    assert 0 < stopped_at < 24
    lines = [ln for ln in err.splitlines() if "resume with:" in ln]
    assert len(lines) == 1, err[-2000:]
    name = signal.Signals(signum).name
    assert lines[0].startswith(f"blindkit: stopped by {name} at step {stopped_at}; resume with: ")
    command = shlex.split(lines[0].split("resume with: ", 1)[1])
    assert command[:2] == ["blindkit", "fit"] and command[-2:] == ["--ckpt_path", str(last)]
    earlier = Untouched(*(p for p in root.rglob("*") if p.is_file()))
    res = run(*command[1:])  # the printed command, as the user would paste it
    assert res.code == 0, res.err[-2000:]
    earlier.check()
    (resumed,) = (root / "version_1").rglob("last.ckpt")
    a, b = torch.load(uninterrupted, weights_only=True), torch.load(resumed, weights_only=True)
    assert b["global_step"] == a["global_step"] == 24
    for key, value in a["state_dict"].items():
        assert torch.equal(value, b["state_dict"][key]), key


@pytest.mark.parametrize(
    ("args", "want"),
    [
        (["fit", "--config", "my recipe.yaml"], "blindkit fit --config 'my recipe.yaml'"),
        (
            ["fit", "--config", "a", "--ckpt_path", "old.ckpt", "--ckpt_path=older.ckpt"],
            "blindkit fit --config a",
        ),
    ],
    ids=["quoted", "old-ckpt-path-dropped"],
)
def test_the_resume_command_is_one_pasteable_line(args: list[str], want: str) -> None:
    line = resume_command(args, Path("r/checkpoints/last.ckpt"))
    assert line == f"{want} --ckpt_path r/checkpoints/last.ckpt"
    assert "\n" not in line


class _Signal(pl.Callback):
    """Send this process ``signals`` (or raise ``KeyboardInterrupt``) after step ``at``."""

    def __init__(self, at: int, signals: list[int | None]) -> None:
        self.at, self.signals = at, signals

    def on_train_batch_end(self, trainer: pl.Trainer, *args: object) -> None:
        if trainer.global_step != self.at:
            return
        for signum in self.signals:
            if signum is None:
                raise KeyboardInterrupt
            os.kill(os.getpid(), signum)
            time.sleep(0.05)  # let the handler run


@pytest.mark.parametrize(
    ("signals", "name", "status"),
    [
        ([signal.SIGTERM], "SIGTERM", 143),
        ([signal.SIGINT], "SIGINT", 130),
        ([signal.SIGINT, signal.SIGINT], "SIGINT", 130),
        ([None], "SIGINT", 130),
    ],
    ids=["SIGTERM", "SIGINT", "SIGINT-twice", "KeyboardInterrupt"],
)
def test_a_stop_in_process_saves_its_step_and_exits_like_a_shell(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    signals: list[int | None],
    name: str,
    status: int,
) -> None:
    """The same stop, in-process (the signal sent from a callback at step 3, mid-epoch)."""
    real = engine.prepare_fit

    def prepare(trainer: pl.Trainer) -> Path | None:
        trainer.callbacks.append(_Signal(3, signals))  # type: ignore[attr-defined]
        return real(trainer)

    monkeypatch.setattr(engine, "prepare_fit", prepare)
    root = tmp_path / "run"
    res = run(*ARGS, "--trainer.default_root_dir", root)
    assert res.code == status, res.err[-2000:]
    assert "Traceback" not in res.err and "error:" not in res.err
    last = root / "checkpoints" / "last.ckpt"
    assert torch.load(last, weights_only=True)["global_step"] == 3
    assert f"stopped by {name} at step 3; resume with: " in res.err
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handler restored


def test_sigterm_before_the_first_step_exits_143_with_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SIGTERM while the recipe is being built (before Lightning's handler): no death by signal."""
    real = engine.build

    def build(*args: object, **kwargs: object) -> engine.Built:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(engine, "build", build)
    root = tmp_path / "run"
    res = run(*ARGS, "--trainer.default_root_dir", root)
    assert res.code == 143, res.err[-2000:]
    assert "Traceback" not in res.err and "error:" not in res.err
    assert "blindkit: stopped by SIGTERM outside the training steps (nothing to resume)" in res.err
    assert not root.exists()
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
