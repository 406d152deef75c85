"""``PlaceRecognitionTask``: retrieval on a frozen encoder's latent, scored by recall@k.

Does a car-blind latent recognise the same place when the cars have changed? A descriptor
head on the frozen latent is trained with a place-aware InfoNCE loss on pairs of the same
place in two runs; validation retrieves every query frame among the database frames and
logs ``val/recall@1`` and ``val/recall@5`` (see :mod:`blindkit_placerec.metrics`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable
from torch import Tensor, nn

from blindkit.downstream import DownstreamTask, load_encoder, probe_channels
from blindkit.registry import register
from blindkit_placerec.heads import DescriptorHead
from blindkit_placerec.losses import place_info_nce
from blindkit_placerec.metrics import RetrievalResult, recall_at_k

__all__ = ["PlaceRecognitionTask"]


@register("downstream_task", "place-recognition")
class PlaceRecognitionTask(DownstreamTask):
    """Train a place descriptor on a frozen encoder; evaluate retrieval across runs.

    Batches: training ``{"image" | "latent", "positive_image" | "positive_latent",
    "translation", "floor"}``; evaluation ``{"image" | "latent", "translation", "floor",
    "role"}`` with ``role`` 0 for database frames and 1 for queries
    (:class:`~blindkit_placerec.data.PlaceDataModule` yields both).

    Args:
        encoder: images -> latent module, or a blindkit checkpoint path.
        head: the descriptor head; ``None`` builds a :class:`DescriptorHead`.
        descriptor_dim: length of the default head's descriptor.
        image_size: input side used to probe the latent's channels.
        temperature: InfoNCE temperature.
        positive_radius: metres within which two frames are the same place (for masking
            in-batch negatives and for recall@k).
        recall_at: the k of recall@k.
        lr: Adam learning rate of the head.
        freeze_encoder: keep the encoder frozen (the question is about its latent).
        cache_latents: let the datamodule encode every frame once.
        optimizer: optional optimiser factory (overrides ``lr``).
        scheduler: optional LR scheduler factory.
    """

    def __init__(
        self,
        encoder: nn.Module | str,
        head: nn.Module | None = None,
        descriptor_dim: int = 128,
        image_size: int = 64,
        temperature: float = 0.07,
        positive_radius: float = 2.0,
        recall_at: Sequence[int] = (1, 5),
        lr: float = 1e-3,
        freeze_encoder: bool = True,
        cache_latents: bool = False,
        optimizer: OptimizerCallable | None = None,
        scheduler: LRSchedulerCallable | None = None,
    ) -> None:
        enc = load_encoder(encoder)
        if head is None:
            head = DescriptorHead(probe_channels(enc, image_size), dim=descriptor_dim)
        super().__init__(enc, head, freeze_encoder, cache_latents, optimizer, scheduler)
        self.save_hyperparameters(ignore=["encoder", "head", "optimizer", "scheduler"])
        if temperature <= 0 or positive_radius <= 0:
            raise ValueError("temperature and positive_radius must be > 0")
        self.temperature, self.positive_radius, self.lr = temperature, positive_radius, lr
        self.recall_at = tuple(int(k) for k in recall_at)
        self._eval: list[tuple[Tensor, Tensor, Tensor, Tensor]] = []
        self.last_result: RetrievalResult | None = None

    def describe(self, batch: dict[str, Any], prefix: str = "") -> Tensor:
        """Descriptors of a batch's ``{prefix}latent`` or ``{prefix}image``."""
        if f"{prefix}latent" in batch:
            return self.head(batch[f"{prefix}latent"].float())
        return self.head(self.encode(batch[f"{prefix}image"]))

    def compute_loss(self, batch: dict[str, Any], stage: str) -> Tensor:
        anchor, positive = self.describe(batch), self.describe(batch, "positive_")
        loss = place_info_nce(
            anchor,
            positive,
            batch["translation"],
            batch["floor"],
            self.positive_radius,
            self.temperature,
        )
        self.log(f"{stage}/loss", loss.detach(), prog_bar=True, batch_size=len(anchor))
        return loss

    # ----------------------------------------------------------------- retrieval
    def _collect(self, batch: dict[str, Any]) -> None:
        with torch.no_grad():
            d = self.describe(batch)
        self._eval.append(
            (d.float().cpu(), batch["translation"].cpu(), batch["floor"].cpu(), batch["role"].cpu())
        )

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._collect(batch)

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._collect(batch)

    def _score(self, stage: str) -> None:
        if not self._eval:
            return
        d, t, f, r = (torch.cat(x) for x in zip(*self._eval, strict=True))
        self._eval.clear()
        db, q = r == 0, r == 1
        if self.trainer.sanity_checking or not bool(db.any()) or not bool(q.any()):
            return
        res = recall_at_k(
            d[q], d[db], t[q], t[db], f[q], f[db], self.positive_radius, self.recall_at
        )
        self.last_result = res
        for k, v in res.recall.items():
            self.log(f"{stage}/recall@{k}", v, prog_bar=k == 1)
        self.log(f"{stage}/queries", float(res.queries))

    def on_validation_epoch_end(self) -> None:
        self._score("val")

    def on_test_epoch_end(self) -> None:
        self._score("test")

    def default_optimizer(self, params: Any) -> torch.optim.Optimizer:
        """Adam at ``lr`` (1e-3) over the head."""
        return torch.optim.Adam(params, lr=self.lr)
