"""The one optimiser-factory convention of blindkit's LightningModules.

A task takes ``optimizer`` and ``scheduler`` as callables (Lightning's ``OptimizerCallable``
and ``LRSchedulerCallable``: a recipe writes ``optimizer: {class_path: torch.optim.AdamW,
init_args: {lr: 1e-4}}``). ``None``, the default, means the task's own
:meth:`~OptimizerFactories.default_optimizer` and
:meth:`~OptimizerFactories.default_scheduler`, which a subclass overrides to change its
defaults; an explicit factory always wins. Only trainable parameters are optimised.

Example:
    >>> import torch
    >>> class Tiny(OptimizerFactories):
    ...     def __init__(self) -> None:
    ...         super().__init__()
    ...         self.layer = torch.nn.Linear(2, 1)
    ...         self.optimizer_factory, self.scheduler_factory = None, None
    ...     def default_optimizer(self, params):
    ...         return torch.optim.SGD(params, lr=0.1)
    >>> type(Tiny().configure_optimizers()).__name__
    'SGD'
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable

__all__ = ["OptimizerFactories"]


class OptimizerFactories(pl.LightningModule):
    """``configure_optimizers`` from ``optimizer_factory`` / ``scheduler_factory`` or defaults.

    A subclass sets both attributes in its constructor (from its ``optimizer`` and
    ``scheduler`` arguments) and overrides :meth:`default_optimizer` (and, if it wants a
    schedule, :meth:`default_scheduler`).
    """

    optimizer_factory: OptimizerCallable | None = None
    scheduler_factory: LRSchedulerCallable | None = None

    def default_optimizer(self, params: Iterable[torch.nn.Parameter]) -> torch.optim.Optimizer:
        """The optimiser used when ``optimizer`` is ``None`` (subclasses implement)."""
        raise NotImplementedError(f"{type(self).__name__} must implement default_optimizer")

    def default_scheduler(self, optimizer: torch.optim.Optimizer) -> Any:
        """The LR scheduler used when ``scheduler`` is ``None``: none."""
        return None

    def configure_optimizers(self) -> Any:
        params = [p for p in self.parameters() if p.requires_grad]
        opt = (self.optimizer_factory or self.default_optimizer)(params)
        sched = (self.scheduler_factory or self.default_scheduler)(opt)
        if sched is None:
            return opt
        return {"optimizer": opt, "lr_scheduler": sched}
