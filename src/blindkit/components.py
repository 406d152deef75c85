"""Import every built-in module that registers components, so the registry is complete.

Each module registers itself with :func:`blindkit.registry.register` when imported; this
module is the single list of them (no ``__subclasses__`` discovery). ``import blindkit``
imports it, so the built-ins are registered before any recipe is read, and the registry itself
imports nothing of blindkit's (no import cycle). It also declares the bases of the kinds whose
base class lives outside blindkit (Lightning's and torch's); the others are declared where
their base is defined.
"""

from __future__ import annotations

import lightning.pytorch as pl
from torch import nn

import blindkit.data.class_sets
import blindkit.data.coco
import blindkit.data.datamodule
import blindkit.data.folders
import blindkit.data.synthetic
import blindkit.downstream.data
import blindkit.downstream.pose_tasks
import blindkit.models.vqvae2
import blindkit.tasks.blind
import blindkit.tasks.vqvae  # noqa: F401
from blindkit.registry import REGISTRY

REGISTRY.declare_base("datamodule", pl.LightningDataModule)
REGISTRY.declare_base("task", pl.LightningModule)
REGISTRY.declare_base("model", nn.Module)
