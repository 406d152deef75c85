"""A ``last.ckpt`` on every stop: the end of training, ``max_time``, Ctrl-C or an error.

Lightning's :class:`~lightning.pytorch.callbacks.ModelCheckpoint` saves at epoch ends (or every
``n`` steps); a run stopped by ``max_time`` or Ctrl-C between two saves loses the steps since
the last one, and a run shorter than an epoch may leave nothing. :class:`SaveLastOnStop` writes
``<checkpoint folder>/last.ckpt`` whenever training ends at a step that was not saved yet, and
:func:`ensure_last_checkpoint` turns ``save_last`` on for the trainer's checkpoint callback.
``blindkit fit`` does both for every recipe, so ``…/checkpoints/last.ckpt`` always exists after a
run and ``--ckpt_path …/last.ckpt`` resumes from where it stopped.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import lightning.pytorch as pl
from lightning.pytorch.callbacks import Callback, ModelCheckpoint

__all__ = ["SaveLastOnStop", "ensure_last_checkpoint", "last_checkpoint_path"]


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
        if not trainer.training:
            return
        try:
            self._save(trainer)
        except Exception as exc:  # never hide the exception that stopped the run
            warnings.warn(
                f"could not save last.ckpt after {type(exception).__name__}: {exc}", stacklevel=2
            )


def ensure_last_checkpoint(trainer: pl.Trainer) -> None:
    """Turn ``save_last`` on and add :class:`SaveLastOnStop` (once) to ``trainer``."""
    cb = _checkpoint_callback(trainer)
    if cb is None:
        return
    if not cb.save_last:
        cb.save_last = True
    callbacks: list[Callback] = trainer.callbacks  # type: ignore[attr-defined]
    if not any(isinstance(c, SaveLastOnStop) for c in callbacks):
        callbacks.append(SaveLastOnStop())
