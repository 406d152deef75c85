"""A ``last.ckpt`` on every stop: the end of training, ``max_time``, Ctrl-C or an error.

Lightning's :class:`~lightning.pytorch.callbacks.ModelCheckpoint` saves at epoch ends (or every
``n`` steps); a run stopped by ``max_time`` or Ctrl-C between two saves loses the steps since
the last one, and a run shorter than an epoch may leave nothing. :class:`SaveLastOnStop` writes
``<checkpoint folder>/last.ckpt`` whenever training ends at a step that was not saved yet, and
:func:`ensure_last_checkpoint` turns ``save_last`` on for the trainer's checkpoint callback.
``blindkit fit`` does both for every recipe, so ``…/checkpoints/last.ckpt`` always exists after a
run and ``--ckpt_path …/last.ckpt`` resumes from where it stopped.

Signals stop a run at the end of a training step, never in the middle of one: ``SIGTERM`` (a
scheduler's stop) through Lightning's own handler, ``SIGINT`` (Ctrl-C) through
:class:`StopOnSignal`, which asks for the same graceful stop (a second Ctrl-C interrupts at
once). ``last.ckpt`` is written, and :func:`stopped_by` names the signal so
:func:`blindkit.engine.run` raises :class:`TrainingStopped` (``blindkit fit`` prints how to
resume and exits 143 or 130). A run whose checkpoints cannot be written (a full disk) does not
try once more on its way out: the error that stopped it is the one reported.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import warnings
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import Any

import lightning.pytorch as pl
from lightning.pytorch.callbacks import Callback, ModelCheckpoint

from blindkit.errors import BlindkitError

__all__ = [
    "SIGNAL_EXIT",
    "SaveLastOnStop",
    "StopOnSignal",
    "TrainingStopped",
    "ensure_last_checkpoint",
    "last_checkpoint_path",
    "stop_on_sigterm",
    "stopped_by",
]

#: The exit status of a run stopped by each signal (128 + the signal's number, as a shell does).
SIGNAL_EXIT = {"SIGTERM": 128 + signal.SIGTERM, "SIGINT": 128 + signal.SIGINT}


class TrainingStopped(BlindkitError):
    """A signal stopped ``fit`` at the end of a step; ``last.ckpt`` holds that step.

    Attributes:
        signal: ``"SIGTERM"`` or ``"SIGINT"``.
        step: the global step the run stopped at.
        checkpoint: the checkpoint to resume from (``None``: none was written).
        exit_code: 143 (SIGTERM) or 130 (SIGINT).
    """

    def __init__(self, signal_name: str, step: int | None, checkpoint: Path | None) -> None:
        self.signal, self.step, self.checkpoint = signal_name, step, checkpoint
        self.exit_code = SIGNAL_EXIT.get(signal_name, 1)
        if step is None:
            super().__init__(
                f"stopped by {signal_name} outside the training steps (nothing to resume)"
            )
            return
        where = f"; {checkpoint} holds it" if checkpoint else "; no checkpoint was written"
        super().__init__(f"training stopped by {signal_name} at step {step}{where}")


@contextlib.contextmanager
def stop_on_sigterm() -> Iterator[None]:
    """``SIGTERM`` outside the training steps (set-up, a data scan) ends in :class:`TrainingStopped`.

    Without it a ``SIGTERM`` before Lightning installs its handler kills the process by the
    signal. While steps run (:class:`StopOnSignal` is active), Lightning's handler stops the
    run after the step instead; this one then does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        if not StopOnSignal.active:
            raise _Terminated  # not an Exception: no `except Exception` on the way swallows it

    saved = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    except _Terminated:
        raise TrainingStopped("SIGTERM", None, None) from None
    finally:
        signal.signal(signal.SIGTERM, saved)


class _Terminated(BaseException):
    """Raised by :func:`stop_on_sigterm`'s handler; it leaves as :class:`TrainingStopped`."""


def _checkpoint_callback(trainer: pl.Trainer) -> ModelCheckpoint | None:
    cb = trainer.checkpoint_callback
    return cb if isinstance(cb, ModelCheckpoint) else None


def last_checkpoint_path(trainer: pl.Trainer) -> Path | None:
    """``<dirpath>/last.ckpt`` of the trainer's checkpoint callback (``None`` without one)."""
    cb = _checkpoint_callback(trainer)
    if cb is None or cb.dirpath is None:
        return None
    return Path(cb.dirpath) / f"{cb.CHECKPOINT_NAME_LAST}{cb.FILE_EXTENSION}"


class SaveLastOnStop(Callback):
    """Write ``last.ckpt`` when training stops at a step no checkpoint holds yet.

    Runs at ``on_train_end`` (normal end, ``max_steps``, ``max_time``, early stopping) and at
    ``on_exception`` (Ctrl-C, an error mid-epoch), on rank zero, only when the trainer has a
    :class:`~lightning.pytorch.callbacks.ModelCheckpoint` (its folder is used).
    """

    def __init__(self) -> None:
        self.saved: Path | None = None

    def _save(self, trainer: pl.Trainer) -> None:
        cb, path = _checkpoint_callback(trainer), last_checkpoint_path(trainer)
        if cb is None or path is None or trainer.global_step == 0:
            return
        if getattr(cb, "_last_global_step_saved", -1) == trainer.global_step and path.is_file():
            return  # the checkpoint callback already holds this step
        trainer.save_checkpoint(path, weights_only=False)  # a full one: it resumes
        self.saved = path

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._save(trainer)

    def on_exception(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, exception: BaseException
    ) -> None:
        if not trainer.training or isinstance(exception, OSError):
            return  # a checkpoint that could not be written: do not try again on the way out
        try:
            self._save(trainer)
        except Exception as exc:  # never hide the exception that stopped the run
            warnings.warn(
                f"could not save last.ckpt after {type(exception).__name__}: {exc}", stacklevel=2
            )


class StopOnSignal(Callback):
    """Ctrl-C (``SIGINT``) during training: stop at the end of the step, as ``SIGTERM`` does.

    From ``on_train_start`` to the end of training, the first ``SIGINT`` asks the trainer for
    the same graceful stop as Lightning's ``SIGTERM`` handler (its loops end the run after the
    step, and ``last.ckpt`` is written); a second one interrupts at once. Only in the main
    thread (where signals can be handled); elsewhere Lightning's ``KeyboardInterrupt`` stays.

    Attributes:
        received: the name of the signal that stopped the run (``None``: none did).
        active: (class) whether some run's training steps are under way in this process.
    """

    active = False

    def __init__(self) -> None:
        self.received: str | None = None
        self._saved: Any = None
        self._trainer: pl.Trainer | None = None

    def _on_sigint(self, signum: int, frame: FrameType | None) -> None:
        connector = getattr(self._trainer, "_signal_connector", None)
        if self.received is not None or connector is None:
            raise KeyboardInterrupt  # the second Ctrl-C: stop now
        self.received = "SIGINT"
        connector.received_sigterm = True  # the loops stop after this step (SIGTERMException)

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if threading.current_thread() is not threading.main_thread() or self._saved is not None:
            return
        self.received, self._trainer = None, trainer
        self._saved = signal.signal(signal.SIGINT, self._on_sigint)
        StopOnSignal.active = True

    def _restore(self) -> None:
        if self._saved is not None:
            signal.signal(signal.SIGINT, self._saved)
            self._saved, self._trainer = None, None
            StopOnSignal.active = False

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._restore()

    def on_exception(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, exception: BaseException
    ) -> None:
        self._restore()

    def teardown(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        self._restore()


def stopped_by(trainer: pl.Trainer) -> str | None:
    """The signal that stopped ``trainer``'s run (``"SIGTERM"``, ``"SIGINT"``), or ``None``."""
    for cb in trainer.callbacks:  # type: ignore[attr-defined]
        if isinstance(cb, StopOnSignal) and cb.received:
            return cb.received
    return "SIGTERM" if trainer.received_sigterm else None


def ensure_last_checkpoint(trainer: pl.Trainer) -> None:
    """Turn ``save_last`` on; add :class:`SaveLastOnStop` and :class:`StopOnSignal` (once)."""
    callbacks: list[Callback] = trainer.callbacks  # type: ignore[attr-defined]
    if not any(isinstance(c, StopOnSignal) for c in callbacks):
        callbacks.append(StopOnSignal())
    cb = _checkpoint_callback(trainer)
    if cb is None:
        return
    if not cb.save_last:
        cb.save_last = True
    if not any(isinstance(c, SaveLastOnStop) for c in callbacks):
        callbacks.append(SaveLastOnStop())
