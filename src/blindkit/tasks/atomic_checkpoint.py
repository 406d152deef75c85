"""Checkpoints that cannot half-happen: Lightning's checkpoint I/O, written atomically.

Lightning's :class:`~lightning.pytorch.plugins.io.TorchCheckpointIO` writes a checkpoint in
place: a full disk, a read-only file system or a kill mid-write leaves a file that
``torch.load`` cannot read where the previous good checkpoint was. :class:`AtomicCheckpointIO`
writes through :func:`blindkit.files.atomic_writer`: a hidden temporary file in the same
folder (``torch.save`` to the open file, flush, ``fsync``) renamed over the target. On any
error the temporary file is removed, the previous file stays, and the error is one
:class:`~blindkit.files.FileError` line naming the checkpoint and the OS's reason
(``cannot write …/last.ckpt: no space left on device``).

:func:`install_atomic_checkpoint_io` gives a trainer this plugin unless the user chose their own
checkpoint I/O (a ``plugins`` entry): ``blindkit fit`` does it for every run.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from lightning.fabric.utilities.cloud_io import _is_local_file_protocol
from lightning.pytorch.plugins.io import TorchCheckpointIO

from blindkit.files import atomic_writer, file_error, os_reason, shown

__all__ = ["AtomicCheckpointIO", "install_atomic_checkpoint_io"]


class AtomicCheckpointIO(TorchCheckpointIO):
    """:class:`TorchCheckpointIO` whose local saves are a temporary file renamed into place.

    Remote paths (``s3://``...) are left to Lightning's own writer.
    """

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: Any, storage_options: Any | None = None
    ) -> None:
        """Write ``checkpoint`` to ``path`` atomically.

        Raises:
            FileError: the checkpoint cannot be written (the message names it and the OS's
                reason); the previous file at ``path``, if any, is unchanged.
            TypeError: ``storage_options`` was given (as :class:`TorchCheckpointIO`).
        """
        if storage_options is not None or not _is_local_file_protocol(path):
            super().save_checkpoint(checkpoint, path, storage_options)
            return
        target = Path(os.fsdecode(path))
        try:
            with atomic_writer(target, overwrite=True) as fh:
                torch.save(checkpoint, fh)
        except RuntimeError as exc:  # torch.save: a failed write, the OSError as its context
            cause = exc.__cause__ or exc.__context__
            if not isinstance(cause, OSError):
                raise
            raise file_error(f"cannot write {shown(target)}: {os_reason(cause)}", cause) from exc


def install_atomic_checkpoint_io(trainer: pl.Trainer) -> bool:
    """Give ``trainer`` an :class:`AtomicCheckpointIO` unless the user chose a checkpoint I/O.

    Returns:
        whether the trainer's checkpoint I/O is now atomic (``False``: the user's is kept).
    """
    strategy = trainer.strategy
    current = strategy.checkpoint_io
    if isinstance(current, AtomicCheckpointIO):
        return True
    if type(current) is not TorchCheckpointIO:  # the user's own plugin (or a wrapper): keep it
        return False
    strategy.checkpoint_io = AtomicCheckpointIO()
    return True
