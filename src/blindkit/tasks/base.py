"""What every VQ-VAE task shares.

The network, the injected optimiser, codebook logging, the non-finite guard, gradient
clipping and checkpoint metadata.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable
from torch import Tensor

from blindkit.checkpoint import (
    NET_CONFIG_KEY,
    TRAIN_SIZE_KEY,
    CheckpointError,
    load_checkpoint,
    vqvae_from_checkpoint,
    weight_mismatch,
)
from blindkit.errors import BlindkitError
from blindkit.images import make_grid, write_png
from blindkit.losses import LossTerms
from blindkit.models.vqvae2 import VQVAE2, VQVAE2Encoding
from blindkit.optim import OptimizerFactories

__all__ = ["NonFiniteLossError", "VQTaskBase", "default_optimizer", "make_grid", "save_image_grid"]


def save_image_grid(grid: Tensor, path: str | Path) -> Path:
    """Write a ``(3, H, W)`` grid in ``[0, 1]`` to ``path`` as PNG.

    The old name and argument order of :func:`blindkit.images.write_png`, which does the writing.
    """
    return write_png(path, grid)


class NonFiniteLossError(BlindkitError, FloatingPointError):
    """A loss term became NaN or infinite; the message names the step and the term."""


def default_optimizer(params: Any) -> torch.optim.Optimizer:
    """Adam with lr 3e-4, the optimiser of the paper's VQ-VAE training.

    :meth:`VQTaskBase.default_optimizer`; kept as a function because run configs saved
    before the one convention (:mod:`blindkit.optim`) name it
    (``optimizer: blindkit.tasks.default_optimizer``).
    """
    return torch.optim.Adam(params, lr=3e-4)


class VQTaskBase(OptimizerFactories):
    """Base of :class:`VQVAETask` and :class:`BlindTask`.

    Args:
        net: the :class:`VQVAE2` to train; ``None`` builds one with default sizes.
        gamma_q: weight of L_q in L_VQ (eq. 4).
        optimizer: a callable from parameters to an optimiser; ``None`` uses
            :meth:`default_optimizer`, Adam 3e-4 (:mod:`blindkit.optim`).
        scheduler: optional callable from an optimiser to an LR scheduler.
        gradient_clip_norm: clip the gradient norm at this value unless the Trainer sets its
            own ``gradient_clip_val``; ``None`` disables. Clipping at 1.0 kept the Siamese
            objective stable where unclipped runs diverged (see the README).
        grid_size: images per row of the validation grid (0 disables it).
        weights: a blindkit checkpoint (of a ``VQVAETask`` or ``BlindTask`` with a network of
            the same sizes) whose network weights, codebooks included, start a new fit: the
            warm start of a blind model from a converged non-blind one. Read once, at the
            start of a fresh ``fit`` (not when it resumes from ``ckpt_path``, whose weights
            win, and never by ``load_from_checkpoint``), with ``weights_only=True``. Only the
            network is taken: optimiser, step and schedule start afresh.
    """

    def __init__(
        self,
        net: VQVAE2 | None = None,
        gamma_q: float = 1.0,
        optimizer: OptimizerCallable | None = None,
        scheduler: LRSchedulerCallable | None = None,
        gradient_clip_norm: float | None = 1.0,
        grid_size: int = 8,
        weights: str | None = None,
    ) -> None:
        super().__init__()
        self.net = net if net is not None else VQVAE2()
        self.weights = weights
        self._weights_loaded = False
        self.gamma_q = gamma_q
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.gradient_clip_norm = gradient_clip_norm
        self.grid_size = grid_size
        # The network's sizes go into the checkpoint beside the hyper-parameters (see
        # on_save_checkpoint), not among them: LightningCLI feeds a checkpoint's
        # hyper-parameters back as constructor arguments on ``--ckpt_path``.
        self.save_hyperparameters(ignore=["net", "optimizer", "scheduler"])
        #: ``(H, W)`` of the last training batch's images, saved for ``blindkit remove``.
        self.train_size: tuple[int, int] | None = None

    # ----------------------------------------------------------------- optimisation
    def default_optimizer(self, params: Any) -> torch.optim.Optimizer:
        """Adam, lr 3e-4 (the paper's VQ-VAE training): :func:`default_optimizer`."""
        return default_optimizer(params)

    def configure_gradient_clipping(
        self,
        optimizer: torch.optim.Optimizer,
        gradient_clip_val: float | int | None = None,
        gradient_clip_algorithm: str | None = None,
    ) -> None:
        if gradient_clip_val is None and self.gradient_clip_norm is not None:
            gradient_clip_val, gradient_clip_algorithm = self.gradient_clip_norm, "norm"
        self.clip_gradients(optimizer, gradient_clip_val, gradient_clip_algorithm)

    # ----------------------------------------------------------------- warm start
    def on_fit_start(self) -> None:
        # After a resume's restore (on_load_checkpoint marks the weights as given), before the
        # first step; load_state_dict copies in place, so the optimiser keeps its parameters.
        if self.weights and not self._weights_loaded:
            self.load_weights(self.weights)

    def load_weights(self, path: str | Path) -> None:
        """Copy the network of the checkpoint ``path`` into :attr:`net` (the ``weights`` warm start).

        The file is read and checked by :func:`blindkit.checkpoint.load_vqvae`'s code (its sizes,
        names, shapes and finite values); then its shapes are compared with this network's.

        Raises:
            CheckpointError: one line naming the file: missing or unsafe, no network sizes or
                weights in it, NaN/infinite weights, or weights of other shapes or names than
                this network's.
        """
        try:
            donor = vqvae_from_checkpoint(load_checkpoint(path), path)
        except CheckpointError as exc:
            raise CheckpointError(f"weights: {exc}") from None
        state = donor.state_dict()
        own = {k: tuple(v.shape) for k, v in self.net.state_dict().items()}
        parts = weight_mismatch(
            own, {k: tuple(v.shape) for k, v in state.items()}, labels=("file", "this network")
        )
        if parts:
            raise CheckpointError(
                f"weights {path}: the network does not match this task's ({'; '.join(parts)}); "
                "give the same net sizes as the run that wrote it"
            )
        self.net.load_state_dict(state)
        self._weights_loaded = True

    # ----------------------------------------------------------------- resume
    def on_train_batch_start(self, batch: Any, batch_idx: int) -> None:
        image = batch.get("image") if isinstance(batch, dict) else None
        if isinstance(image, Tensor) and image.ndim == 4:
            self.train_size = (int(image.shape[-2]), int(image.shape[-1]))

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # The network's constructor arguments, read back by blindkit.checkpoint.load_vqvae.
        checkpoint[NET_CONFIG_KEY] = self.net.config
        if self.train_size is not None:  # the size `blindkit remove` works at by default
            checkpoint[TRAIN_SIZE_KEY] = list(self.train_size)
        # RNG states (plain tensors, safe under weights_only) so a resumed run draws the same
        # dead-code restarts and overlays as an uninterrupted one.
        rng: dict[str, Any] = {"torch": torch.get_rng_state()}
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            rng["cuda"] = torch.cuda.get_rng_state_all()
        checkpoint["blindkit_rng"] = rng

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        self._weights_loaded = True  # a checkpoint's own weights win over ``weights``
        size = checkpoint.get(TRAIN_SIZE_KEY)
        if isinstance(size, (list, tuple)) and len(size) == 2:
            self.train_size = (int(size[0]), int(size[1]))
        rng = checkpoint.get("blindkit_rng")
        if not rng:
            return
        torch.set_rng_state(rng["torch"])
        if "cuda" in rng and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(rng["cuda"])

    # ----------------------------------------------------------------- the contract
    def compute_losses(
        self, batch: Any, update: bool | None = None
    ) -> tuple[LossTerms, Tensor, VQVAE2Encoding]:
        """One forward pass: ``(terms, reconstructions, encoding)`` (every task's contract).

        Args:
            batch: the task's batch (a :class:`~blindkit.batch.BlindBatch` for blinding).
            update: whether the EMA codebooks update (``None``: in training mode).

        Returns:
            ``terms``, a NamedTuple of the loss terms (:class:`~blindkit.losses.LossTerms`:
            ``total`` and ``as_dict()``); the reconstructions of every image the network saw,
            along the batch axis; and the :class:`~blindkit.models.VQVAE2Encoding`.
        """
        raise NotImplementedError(f"{type(self).__name__} must implement compute_losses")

    # ----------------------------------------------------------------- guards, logging
    def check_finite(self, terms: dict[str, Tensor]) -> None:
        """Raise :class:`NonFiniteLossError` naming the step and the first bad term."""
        total = terms["loss"]
        if bool(torch.isfinite(total.detach())):
            return
        bad = [k for k, v in terms.items() if k != "loss" and not bool(torch.isfinite(v))]
        name = bad[0] if bad else "loss"
        raise NonFiniteLossError(
            f"non-finite loss at step {self.global_step} (epoch {self.current_epoch}): term "
            f"{name!r} = {float(terms[name])}; lower the learning rate, enable "
            "gradient_clip_norm, or try precision 32-true"
        )

    def log_codebooks(self, enc: VQVAE2Encoding, stage: str) -> None:
        """Log per-level perplexity, usage and dead codes."""
        train = stage == "train"
        for level, out in (("top", enc.top), ("bottom", enc.bottom)):
            health = (
                ("perplexity", out.perplexity),
                ("usage", out.usage),
                ("dead_codes", out.dead_codes.float()),
            )
            for name, value in health:
                self.log(
                    f"{stage}/{name}_{level}",
                    value,
                    on_step=train,
                    on_epoch=not train,
                    sync_dist=not train,
                )

    def log_terms(self, terms: dict[str, Tensor], stage: str, batch_size: int) -> None:
        """Log every loss term under ``stage/``."""
        self.log_dict(
            {f"{stage}/{k}": v.detach() for k, v in terms.items()},
            prog_bar=False,
            on_step=stage == "train",
            on_epoch=stage != "train",
            batch_size=batch_size,
            sync_dist=stage != "train",
        )
        self.log(
            f"{stage}_loss",
            terms["loss"].detach(),
            prog_bar=True,
            batch_size=batch_size,
            on_step=stage == "train",
            on_epoch=stage != "train",
            sync_dist=stage != "train",
        )

    def log_grid(self, name: str, rows: list[Tensor]) -> None:
        """Log an image grid (one row per tensor) through the logger, or save a PNG."""
        if self.grid_size <= 0 or self.trainer.sanity_checking or not self.trainer.is_global_zero:
            return
        n = min(self.grid_size, rows[0].shape[0])
        grid = make_grid(torch.cat([r[:n].detach().float().clamp(0, 1).cpu() for r in rows]), n)
        logger = self.logger
        exp = getattr(logger, "experiment", None)
        if exp is not None and hasattr(exp, "add_image"):
            exp.add_image(name, grid, self.global_step)
        elif logger is not None and hasattr(logger, "log_image"):
            logger.log_image(key=name, images=[grid])
        elif logger is not None and logger.log_dir is not None:
            write_png(Path(logger.log_dir) / "images" / f"{name}_{self.global_step:07d}.png", grid)
