"""Where a resumed run starts: the next batch of the checkpoint, whatever the new limits.

Lightning saves its epoch checkpoints (and ``last.ckpt``) in ``on_train_epoch_end``, after it
counted the epoch as processed but before it counted it as completed. Two of those checkpoints
resumed at the wrong place, so a resumed run with a larger ``max_epochs`` stopped one epoch
short of a fresh run (step 12 where a fresh one reaches 16):

* **an epoch that ended** (all its batches ran): Lightning starts the next epoch, but the
  datamodule's saved position still says "all batches of this epoch seen", so its sampler
  skipped the whole first resumed epoch (an empty epoch, counted).
* **an epoch cut short** (``max_steps`` or a stop request ended it early): Lightning took the
  epoch as finished when the new limit is ``max_epochs``, and the rest of its batches were never
  trained on.

:class:`ResumePoint` corrects the checkpoint as it is read, before the loops and the data
loaders are restored: an ended epoch resumes at batch 0 of the next one (the loop state of a
run about to start it, the datamodule's position reset), a cut-short epoch resumes as the
mid-epoch checkpoint it is. (An LR scheduler stepped per *epoch* is stepped after the epoch
checkpoint is saved; its step for the ended epoch is not replayed.) A resumed run then trains to the new ``max_epochs``
or ``max_steps`` and ends where a fresh run of the same seed does.
"""

from __future__ import annotations

from typing import Any

import lightning.pytorch as pl
from lightning.pytorch.callbacks import Callback

__all__ = ["ResumePoint", "correct_resume_point"]


def _progress(state: dict[str, Any], key: str) -> dict[str, int] | None:
    node = state.get(key)
    total = node.get("total") if isinstance(node, dict) else None
    return total if isinstance(total, dict) else None


def correct_resume_point(checkpoint: dict[str, Any], datamodule: Any = None) -> str:
    """Correct ``checkpoint`` (in place) saved at an epoch end; returns what was done.

    Args:
        checkpoint: the loaded checkpoint (its ``loops`` and the datamodule's state).
        datamodule: the trainer's datamodule; its saved ``batches`` position is reset when
            the epoch ended (its state is under its class name, as Lightning saves it).

    Returns:
        ``"ended"``, ``"cut short"`` or ``""`` (nothing to correct).
    """
    fit = checkpoint.get("loops", {}).get("fit_loop")
    if not isinstance(fit, dict):
        return ""
    epochs = _progress(fit, "epoch_progress")
    batch_node = fit.get("epoch_loop.batch_progress")
    if epochs is None or not isinstance(batch_node, dict):
        return ""
    current = batch_node.get("current", {})
    at_epoch_end = (
        epochs.get("ready") == epochs.get("started") == epochs.get("processed")
        and epochs.get("completed") == int(epochs.get("processed", 0)) - 1
    )
    if not at_epoch_end or current.get("completed") != current.get("processed"):
        return ""
    if batch_node.get("is_last_batch"):  # every batch of the epoch ran: start the next one
        _start_next_epoch(fit, batch_node)
        key = type(datamodule).__qualname__ if datamodule is not None else None
        state = checkpoint.get(key) if key else None
        if isinstance(state, dict) and "batches" in state:
            state["batches"] = 0
            datamodule.load_state_dict(state)  # restored already: hand it the corrected one
        return "ended"
    # cut short: the epoch is mid-way, as if saved at its last batch's end
    for tracker in (fit["epoch_progress"]["total"], fit["epoch_progress"]["current"]):
        tracker["processed"] = tracker["completed"]
    return "cut short"


def _zero(progress: Any) -> None:
    if isinstance(progress, dict):
        for part in ("total", "current"):
            if isinstance(progress.get(part), dict):
                progress[part] = dict.fromkeys(progress[part], 0)
        if "is_last_batch" in progress:
            progress["is_last_batch"] = False


def _start_next_epoch(fit: dict[str, Any], batch_node: dict[str, Any]) -> None:
    """The loop state of a run about to start the epoch after the one that ended."""
    for part in ("total", "current"):
        tracker = fit["epoch_progress"][part]
        tracker["completed"] = tracker["processed"]
    batch_node["current"] = dict.fromkeys(batch_node["current"], 0)
    batch_node["is_last_batch"] = False
    _zero(fit.get("epoch_loop.val_loop.batch_progress"))


class ResumePoint(Callback):
    """Apply :func:`correct_resume_point` to the checkpoint a ``fit`` resumes from."""

    def __init__(self) -> None:
        self.corrected = ""

    def on_load_checkpoint(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, checkpoint: dict[str, Any]
    ) -> None:
        if trainer.state.fn == "fit":
            self.corrected = correct_resume_point(checkpoint, getattr(trainer, "datamodule", None))
