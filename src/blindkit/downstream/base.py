"""``DownstreamTask``: a head trained on the latent of a frozen (blind) encoder.

The encoder is given as any ``nn.Module`` from images to a latent map, or as the path of a
blindkit checkpoint (its VQ-VAE-2 is rebuilt with :func:`blindkit.checkpoint.load_vqvae` and
wrapped in :class:`blindkit.models.LatentEncoder`). A frozen encoder has
``requires_grad = False`` and stays in eval mode whatever ``train()`` is called with, so its
BatchNorm statistics and EMA codebooks never move.

A user adds a downstream task by subclassing :class:`DownstreamTask`, implementing
``compute_loss`` (and, if wanted, ``evaluate``), and registering the class::

    from blindkit.registry import register

    @register("downstream_task", "my-task")
    class MyTask(DownstreamTask):
        def compute_loss(self, batch, stage): ...

Batches may carry a precomputed ``"latent"`` instead of ``"image"``: a datamodule with a
``cache_latents(encode)`` method is asked to precompute them once (``cache_latents=True``),
which is exact for a frozen encoder and makes head training far cheaper.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable
from torch import Tensor, nn

from blindkit.checkpoint import load_vqvae
from blindkit.models.vqvae2 import LatentEncoder
from blindkit.optim import OptimizerFactories
from blindkit.registry import REGISTRY

__all__ = ["DownstreamTask", "load_encoder", "probe_channels"]


def load_encoder(encoder: nn.Module | str | Path) -> nn.Module:
    """``encoder`` itself, or the :class:`LatentEncoder` of the blindkit checkpoint it names."""
    if isinstance(encoder, nn.Module):
        return encoder
    return LatentEncoder(load_vqvae(encoder))


@torch.no_grad()
def probe_channels(encoder: nn.Module, image_size: int = 64, in_channels: int = 3) -> int:
    """Channels of ``encoder``'s output: its ``latent_channels`` or a probe forward pass."""
    channels = getattr(encoder, "latent_channels", None)
    if isinstance(channels, int):
        return channels
    was = encoder.training
    encoder.eval()
    out = encoder(torch.zeros(1, in_channels, image_size, image_size))
    encoder.train(was)
    if not isinstance(out, Tensor) or out.ndim != 4:
        raise ValueError(
            f"the encoder must map images to a (B, C, h, w) latent, got {type(out).__name__}"
            + (f" of shape {tuple(out.shape)}" if isinstance(out, Tensor) else "")
        )
    return int(out.shape[1])


class DownstreamTask(OptimizerFactories):
    """Base of tasks that train a head on an encoder's latent.

    Args:
        encoder: images -> latent ``nn.Module``, or a blindkit checkpoint path.
        head: the trainable head (latent -> task output).
        freeze_encoder: freeze the encoder (the paper's setting); ``False`` trains it too.
        cache_latents: ask the datamodule to precompute the latents once (frozen only).
        optimizer: optimiser factory over the trainable parameters; ``None`` uses
            :meth:`default_optimizer` (:mod:`blindkit.optim`).
        scheduler: LR scheduler factory; ``None`` uses :meth:`default_scheduler`.
        augment: train-time augmentation of the batch's images before they are encoded
            (e.g. :class:`~blindkit.downstream.PoseAugmentation`); it cannot reach cached
            latents, so it is refused with ``cache_latents=True``.
    """

    def __init__(
        self,
        encoder: nn.Module | str,
        head: nn.Module,
        freeze_encoder: bool = True,
        cache_latents: bool = False,
        optimizer: OptimizerCallable | None = None,
        scheduler: LRSchedulerCallable | None = None,
        augment: nn.Module | None = None,
    ) -> None:
        super().__init__()
        if augment is not None and cache_latents and freeze_encoder:
            raise ValueError(
                "augment and cache_latents exclude each other: cached latents are encoded once, "
                "before any augmentation; set cache_latents=False to augment"
            )
        self.augment = augment
        self.encoder = load_encoder(encoder)
        self.head = head
        self.freeze_encoder = freeze_encoder
        self.cache_latents = cache_latents and freeze_encoder
        self.optimizer_factory, self.scheduler_factory = optimizer, scheduler
        if freeze_encoder:
            self.encoder.requires_grad_(False)
            self.encoder.eval()

    # ----------------------------------------------------------------- frozen encoder
    def train(self, mode: bool = True) -> DownstreamTask:
        """Set train/eval mode; a frozen encoder always stays in eval mode."""
        super().train(mode)
        if self.freeze_encoder:
            self.encoder.eval()
        return self

    def on_train_epoch_start(self) -> None:
        # Lightning keeps the mode a module had before fit(); a task evaluated first would
        # otherwise train its head with BatchNorm and dropout in eval mode.
        self.train()

    def encode(self, images: Tensor) -> Tensor:
        """The encoder's latent of ``images`` (no graph when frozen)."""
        if self.freeze_encoder:
            with torch.no_grad():
                return self.encoder(images)
        return self.encoder(images)

    def latent(self, batch: dict[str, Any]) -> Tensor:
        """The batch's ``"latent"`` if precomputed, else the encoding of ``"image"``."""
        if "latent" in batch:
            return batch["latent"].float()
        if "image" not in batch:
            raise KeyError(
                f"a downstream batch needs 'image' or 'latent'; got keys {sorted(batch)}"
            )
        images = batch["image"]
        if self.training and self.augment is not None:
            images = self.augment(images)
        return self.encode(images)

    def forward(self, images: Tensor) -> Any:
        return self.head(self.encode(images))

    def setup(self, stage: str) -> None:
        if not self.cache_latents or self._trainer is None:
            return
        dm = getattr(self.trainer, "datamodule", None)
        if dm is not None and hasattr(dm, "cache_latents"):
            dm.cache_latents(self.encode)

    # ----------------------------------------------------------------- optimisation
    def default_optimizer(self, params: Any) -> torch.optim.Optimizer:
        """Adam, lr 1e-4 (the paper's pose-regression setting)."""
        return torch.optim.Adam(params, lr=1e-4)

    # ----------------------------------------------------------------- the task
    def compute_loss(self, batch: dict[str, Any], stage: str) -> Tensor:
        """The loss of a batch (subclasses implement); log what you like under ``stage/``."""
        raise NotImplementedError(f"{type(self).__name__} must implement compute_loss")

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> Tensor:
        return self.compute_loss(batch, "train")

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self.compute_loss(batch, "val")

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self.compute_loss(batch, "test")


REGISTRY.declare_base("downstream_task", DownstreamTask)  # checked at registration
