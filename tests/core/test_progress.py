"""Progress output for logs (issue 29): plain lines when stderr is not a terminal, bars on one."""

from __future__ import annotations

import io

import pytest
from lightning.pytorch.callbacks import TQDMProgressBar

from blindkit import engine
from blindkit.progress import ProgressError, bar
from blindkit.tasks.progress_bar import LogProgressBar, for_logs

TINY = "experiments/tiny_blind"


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def _trainer(tmp_path, **over):
    cfg = {
        "trainer.max_steps": 5,
        "trainer.enable_progress_bar": True,
        "trainer.limit_val_batches": 0,
        "trainer.default_root_dir": str(tmp_path),
        **over,
    }
    return engine.build([TINY], cfg, save_config=False)


def test_a_log_gets_lines_not_redraws(tmp_path, monkeypatch) -> None:
    """Not a terminal: Lightning's bar is swapped; every line is whole, no carriage returns."""
    monkeypatch.setattr("sys.stderr", io.StringIO())
    built = _trainer(tmp_path)
    assert for_logs(built.trainer)
    pb = built.trainer.progress_bar_callback
    assert isinstance(pb, LogProgressBar)
    log = io.StringIO()
    pb.interval, pb.file = 0.0, log
    engine.run(built)
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert lines[-1].startswith("fit: epoch") and "step 5/5 (100%)" in lines[-1], lines
    assert any("train_loss=" in ln for ln in lines)
    assert len(lines) >= 5  # one per step at interval 0, plus epoch ends
    assert lines[-1].endswith("(done)")


def test_lines_are_rate_limited(tmp_path, monkeypatch) -> None:
    """At the default interval a short run prints only its last line."""
    monkeypatch.setattr("sys.stderr", io.StringIO())
    built = _trainer(tmp_path)
    for_logs(built.trainer)
    pb = built.trainer.progress_bar_callback
    assert isinstance(pb, LogProgressBar)
    log = io.StringIO()
    pb.file = log
    engine.run(built)
    lines = log.getvalue().splitlines()
    assert len(lines) == 1 and "step 5/5 (100%)" in lines[0], lines
    assert lines[0].endswith("(done)")


def test_a_terminal_keeps_the_bar(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr("sys.stderr", _Tty())
    built = _trainer(tmp_path)
    assert not for_logs(built.trainer)
    assert type(built.trainer.progress_bar_callback) is TQDMProgressBar


@pytest.mark.parametrize(("mode", "tty", "swapped"), [("bar", False, False), ("lines", True, True)])
def test_the_environment_chooses(tmp_path, monkeypatch, mode, tty, swapped) -> None:
    monkeypatch.setenv("BLINDKIT_PROGRESS", mode)
    monkeypatch.setattr("sys.stderr", _Tty() if tty else io.StringIO())
    built = _trainer(tmp_path)
    assert for_logs(built.trainer) is swapped


def test_a_bad_environment_value_is_named(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("BLINDKIT_PROGRESS", "fancy")
    built = _trainer(tmp_path)
    with pytest.raises(ProgressError, match="BLINDKIT_PROGRESS='fancy'"):
        for_logs(built.trainer)


def test_no_bar_asked_none_given(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr("sys.stderr", io.StringIO())
    built = _trainer(tmp_path, **{"trainer.enable_progress_bar": False})
    assert not for_logs(built.trainer)
    assert built.trainer.progress_bar_callback is None


def test_loop_bars_redraw_rarely_in_a_log() -> None:
    log, tty = io.StringIO(), _Tty()
    assert bar(total=3, file=log).mininterval == 30.0
    assert bar(total=3, file=tty).mininterval < 1.0
    loop = io.StringIO()
    with bar(total=100, desc="demo", file=loop) as b:
        for _ in range(100):
            b.update(1)
    assert loop.getvalue().count("\r") <= 3  # the first draw and the close, not 100 redraws
