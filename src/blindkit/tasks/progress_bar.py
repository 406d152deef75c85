"""Training progress as plain lines, for logs: the bar ``blindkit fit`` uses off a terminal.

:func:`for_logs` swaps Lightning's default :class:`~lightning.pytorch.callbacks.TQDMProgressBar`
for :class:`LogProgressBar` when stderr is not a terminal (see :mod:`blindkit.progress`): a
line at most every :data:`~blindkit.progress.LOG_INTERVAL_S` seconds (at a step or an epoch's
end), one after each validation and one at the end, e.g.
``fit: epoch 0 step 120/1500 (8%) 2.1 it/s eta 10:57 train_loss=0.123``.
"""

from __future__ import annotations

import math
import sys
import time
from typing import IO, Any

import lightning.pytorch as pl
from lightning.pytorch.callbacks import Callback, ProgressBar, TQDMProgressBar

from blindkit.progress import LOG_INTERVAL_S, lines_wanted

__all__ = ["LogProgressBar", "for_logs"]


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class LogProgressBar(ProgressBar):
    """Training progress as plain lines: every ``interval`` seconds, per validation, at the end.

    Args:
        interval: seconds between two lines.
        file: where to print (default: stderr, read when printing).
    """

    def __init__(self, interval: float = LOG_INTERVAL_S, file: IO[str] | None = None) -> None:
        super().__init__()
        self.interval = interval
        self.file = file
        self._enabled = True
        self._start = 0.0
        self._last = 0.0
        self._start_step = 0

    def disable(self) -> None:
        """Print nothing (Lightning calls this on ranks other than 0)."""
        self._enabled = False

    def enable(self) -> None:
        """Print again."""
        self._enabled = True

    def _print(self, text: str) -> None:
        if self._enabled:
            print(text, file=self.file or sys.stderr, flush=True)

    def _line(self, trainer: pl.Trainer, pl_module: pl.LightningModule, what: str) -> str:
        step = trainer.global_step
        limit = trainer.max_steps if trainer.max_steps and trainer.max_steps > 0 else None
        if limit is None and trainer.max_epochs is not None and trainer.max_epochs > 0:
            per_epoch = self.total_train_batches
            if isinstance(per_epoch, int):
                limit = per_epoch * trainer.max_epochs // max(1, trainer.accumulate_grad_batches)
        elapsed = time.monotonic() - self._start
        rate = (step - self._start_step) / elapsed if elapsed > 0 else 0.0
        parts = [f"fit: epoch {trainer.current_epoch}", f"step {step}"]
        if limit:
            parts[-1] += f"/{limit} ({100 * step / limit:.0f}%)"
        parts.append(f"{rate:.2f} it/s" if rate < 10 else f"{rate:.0f} it/s")
        if limit and rate > 0:
            parts.append(f"eta {_clock((limit - step) / rate)}")
        metrics = self.get_metrics(trainer, pl_module)
        shown = [f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in metrics.items()]
        shown = [s for s in shown if not s.startswith("v_num=")]
        return " ".join(parts + shown[:6]) + (f" ({what})" if what else "")

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        """Start the clock."""
        self._start = self._last = time.monotonic()
        self._start_step = trainer.global_step

    def on_train_batch_end(
        self,
        trainer: pl.Trainer,
        pl_module: pl.LightningModule,
        outputs: Any,
        batch: Any,
        batch_idx: int,
    ) -> None:
        """A line when ``interval`` seconds have passed since the last."""
        now = time.monotonic()
        if now - self._last >= self.interval:
            self._last = now
            self._print(self._line(trainer, pl_module, ""))

    def on_train_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        """A line at an epoch's end when ``interval`` seconds have passed since the last."""
        now = time.monotonic()
        if now - self._last >= self.interval:
            self._last = now
            self._print(self._line(trainer, pl_module, "epoch end"))

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        """A line with the validation metrics (not during the sanity check)."""
        if not trainer.sanity_checking and trainer.state.fn == "fit":
            self._last = time.monotonic()
            self._print(self._line(trainer, pl_module, "validated"))

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        """The last line: where training stopped."""
        self._print(self._line(trainer, pl_module, "done"))


def for_logs(trainer: pl.Trainer) -> bool:
    """Swap Lightning's default bar for :class:`LogProgressBar` when stderr is no terminal.

    Only an instance of Lightning's own :class:`~lightning.pytorch.callbacks.TQDMProgressBar`
    (the default) is replaced; a bar of another class, or none, is left alone;
    ``BLINDKIT_PROGRESS`` overrides (:func:`blindkit.progress.lines_wanted`). Returns whether
    it swapped.

    Raises:
        ProgressError: ``BLINDKIT_PROGRESS`` holds another value.
    """
    if not lines_wanted():
        return False
    callbacks: list[Callback] = trainer.callbacks  # type: ignore[attr-defined]
    for i, cb in enumerate(callbacks):
        if type(cb) is TQDMProgressBar:
            callbacks[i] = LogProgressBar()
            return True
    return False
