"""Import every built-in module that registers components, so the registry is complete.

Each module registers itself with :func:`blindkit.registry.register` when imported; this
module is the single list of them (no ``__subclasses__`` discovery).
"""

from __future__ import annotations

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
