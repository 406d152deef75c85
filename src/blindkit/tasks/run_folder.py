"""A folder per ``fit``: a second run into a used ``default_root_dir`` never touches the first.

With a logger, Lightning already gives each run its own ``<logger>/version_N`` folder (its
``config.yaml`` and ``checkpoints/`` inside). Without one (``logger: false``, as most blindkit
recipes have), every run wrote ``<root>/config.yaml`` and ``<root>/checkpoints/``: a second run
replaced the first one's ``config.yaml`` and saved ``last-v1.ckpt`` next to its ``last.ckpt``.

:func:`prepare_fit` readies a trainer for ``fit``: atomic checkpoints
(:mod:`~blindkit.tasks.atomic_checkpoint`), ``last.ckpt`` on every stop
(:mod:`~blindkit.tasks.last_checkpoint`), the resume point (:mod:`~blindkit.tasks.resume_point`),
progress lines when stderr is not a terminal (:mod:`~blindkit.tasks.progress_bar`) and, when the root holds an earlier run, a new ``<root>/version_N`` folder for this run's
``checkpoints/`` and ``config.yaml`` (:class:`RunConfig` writes it there). A run that writes
nothing else (no logger, ``enable_checkpointing: false``, as ``trainer/smoke``) writes no
``config.yaml`` either.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning.pytorch as pl
from lightning.pytorch.callbacks import Callback, ModelCheckpoint
from lightning.pytorch.cli import SaveConfigCallback

from blindkit.files import FileError, os_reason, shown
from blindkit.tasks.atomic_checkpoint import install_atomic_checkpoint_io
from blindkit.tasks.last_checkpoint import ensure_last_checkpoint
from blindkit.tasks.progress_bar import for_logs
from blindkit.tasks.resume_point import ResumePoint

__all__ = ["RunConfig", "checkpoints", "new_run_folder", "prepare_fit"]


def checkpoints(trainer: pl.Trainer) -> bool:
    """Whether ``trainer`` writes checkpoints (it has a ``ModelCheckpoint``)."""
    return isinstance(trainer.checkpoint_callback, ModelCheckpoint)


def _used(root: Path) -> bool:
    return (root / "checkpoints").exists() or (root / "config.yaml").exists()


def new_run_folder(root: Path) -> Path | None:
    """``root/version_N`` (the first free ``N`` from 1) when ``root`` holds a run, else ``None``."""
    if not _used(root):
        return None
    n = 1
    while (root / f"version_{n}").exists():
        n += 1
    return root / f"version_{n}"


class RunConfig(SaveConfigCallback):
    """LightningCLI's ``config.yaml`` writer, into the run's own folder.

    Attributes:
        run_dir: where ``config.yaml`` goes (``None``: the trainer's ``log_dir``, as
            LightningCLI does).
    """

    run_dir: Path | None = None

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        """Write ``config.yaml`` (see the class).

        Raises:
            FileError: it cannot be written (a full or read-only disk), naming it and why.
        """
        if self.already_saved:
            return
        if not trainer.loggers and not checkpoints(trainer):
            self.already_saved = True  # a run that writes nothing (trainer/smoke)
            return
        folder = self.run_dir if self.run_dir is not None else Path(trainer.log_dir or ".")
        try:
            if self.run_dir is None or not self.save_to_log_dir:
                super().setup(trainer, pl_module, stage)
                return
            if trainer.is_global_zero:
                self.run_dir.mkdir(parents=True, exist_ok=True)
                self.parser.save(
                    self.config,
                    str(self.run_dir / self.config_filename),
                    skip_none=False,
                    overwrite=False,
                    multifile=self.multifile,
                )
                self.save_config(trainer, pl_module, stage)
        except OSError as exc:
            path = folder / self.config_filename
            raise FileError(f"cannot write {shown(path)}: {os_reason(exc)}") from exc
        self.already_saved = bool(trainer.strategy.broadcast(True))


def prepare_fit(trainer: pl.Trainer) -> Path | None:
    """Ready ``trainer`` for ``fit`` (see the module); returns its new run folder, if any."""
    install_atomic_checkpoint_io(trainer)
    ensure_last_checkpoint(trainer)
    for_logs(trainer)  # plain progress lines when stderr is not a terminal
    callbacks: list[Callback] = trainer.callbacks  # type: ignore[attr-defined]
    if not any(isinstance(c, ResumePoint) for c in callbacks):
        callbacks.append(ResumePoint())
    if trainer.loggers:
        return None  # the logger's own version folders
    folder = new_run_folder(Path(trainer.default_root_dir))
    if folder is None:
        return None
    cb: Any = trainer.checkpoint_callback
    if isinstance(cb, ModelCheckpoint) and cb.dirpath is None:
        cb.dirpath = str(folder / "checkpoints")
    for c in callbacks:
        if isinstance(c, RunConfig):
            c.run_dir = folder
    return folder
