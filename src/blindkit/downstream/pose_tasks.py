"""Pose regression (§IV-A): a head on a frozen encoder, and the PoseNet baseline.

Both regress a translation and a log-quaternion, trained with the learnable homoscedastic
loss of Kendall and Cipolla (2017) initialised at ``s_x = 0``, ``s_q = -3``; the network
predicts translations normalised by the training set's mean and standard deviation, and the
translation residual is taken in metres after de-normalisation (the scale Kendall's
initialisation was chosen for: with unit-scale residuals the rotation term, weighted
e^3 = 20, drowns the translation term). Adam at 1e-4 with a StepLR (gamma 0.5). Batches
follow :class:`PoseBatch`.

**The storey term** (not in the paper; off unless the head outputs storey logits, e.g.
``PoseHead(storeys=6)``): a cross-entropy of the head's storey logits against the batch's
``floor`` labels, weighted by ``storey_weight``, and (``storey_anchor``) the height predicted
as the training frames' mean height on the most likely storey plus the head's z output in
metres. A car park's storeys are discrete and nearly identical; regressed from the L1 pose
residual alone the height drifts to the building's middle (docs/localisation.md measures it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypedDict

import torch
import torch.nn.functional as F
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable
from torch import Tensor, nn

from blindkit.checkpoint import CheckpointError
from blindkit.downstream.base import DownstreamTask, load_encoder, probe_channels
from blindkit.downstream.heads import PoseHead, ResNetBackbone
from blindkit.downstream.losses import HomoscedasticPoseLoss
from blindkit.downstream.metrics import PoseErrorMetric
from blindkit.downstream.pose import quat_exp, quat_hemisphere, quat_log, quat_normalize
from blindkit.registry import register

__all__ = ["PoseBatch", "PoseNetTask", "PoseRegressionTask"]


class PoseBatch(TypedDict, total=False):
    """A batch of posed frames.

    Keys:
        image: ``(B, 3, H, W)`` frames in ``[0, 1]`` (or ``latent`` instead).
        latent: ``(B, C, h, w)`` precomputed encoder output.
        translation: ``(B, 3)`` positions (metres, world frame).
        quaternion: ``(B, 4)`` unit quaternions ``(w, x, y, z)``.
        floor: ``(B,)`` storey labels.
        frame: ``(B,)`` frame indices.
    """

    image: Tensor
    latent: Tensor
    translation: Tensor
    quaternion: Tensor
    floor: Tensor
    frame: Tensor


@register("downstream_task", "pose-regression")
class PoseRegressionTask(DownstreamTask):
    """Regress 6-DoF camera poses from a frozen encoder's latent (the paper's VQ-VAE PoseNet).

    Args:
        encoder: images -> latent module, or a blindkit checkpoint path.
        head: the pose head; ``None`` builds a :class:`PoseHead` for the encoder's channels.
        image_size: input side used to probe the latent's channels when the encoder does not
            say (``latent_channels``).
        s_x: initial translation log-variance of the homoscedastic loss.
        s_q: initial rotation log-variance.
        learn_loss_weights: learn ``s_x`` and ``s_q``.
        translation_mean: training-set mean position; ``None`` takes it from the datamodule's
            ``pose_statistics()`` at fit time.
        translation_std: training-set standard deviation per axis (same default).
        min_std: floor of the standard deviation (a single storey has almost no z spread).
        lr: Adam learning rate.
        lr_step: epochs between learning-rate halvings (StepLR).
        lr_gamma: StepLR factor.
        freeze_encoder: keep the encoder frozen.
        cache_latents: let the datamodule precompute latents once.
        optimizer: optional optimiser factory (overrides ``lr``).
        scheduler: optional scheduler factory (overrides ``lr_step``/``lr_gamma``).
        augment: train-time augmentation of the images before encoding (e.g.
            :class:`~blindkit.downstream.PoseAugmentation`; not with ``cache_latents``).
        storey_weight: weight of the storey cross-entropy (heads with storey logits only).
            At 1 the pose terms drowned it: PoseNet on the car park put 21 % of its own
            training frames on the right storey; at 10, 100 % (docs/localisation.md).
        storey_anchor: with storey logits, predict the height from the most likely storey's
            mean training height plus the head's z output (metres); ``False`` keeps the
            regressed height and uses the logits only for the cross-entropy.
    """

    t_mean: Tensor
    t_std: Tensor
    stats_ready: Tensor
    storey_z: Tensor
    storey_ready: Tensor

    def __init__(
        self,
        encoder: nn.Module | str,
        head: nn.Module | None = None,
        image_size: int = 64,
        s_x: float = 0.0,
        s_q: float = -3.0,
        learn_loss_weights: bool = True,
        translation_mean: list[float] | None = None,
        translation_std: list[float] | None = None,
        min_std: float = 0.5,
        lr: float = 1e-4,
        lr_step: int = 30,
        lr_gamma: float = 0.5,
        freeze_encoder: bool = True,
        cache_latents: bool = False,
        optimizer: OptimizerCallable | None = None,
        scheduler: LRSchedulerCallable | None = None,
        augment: nn.Module | None = None,
        storey_weight: float = 10.0,
        storey_anchor: bool = True,
    ) -> None:
        enc = load_encoder(encoder)
        head = head if head is not None else PoseHead(probe_channels(enc, image_size))
        super().__init__(enc, head, freeze_encoder, cache_latents, optimizer, scheduler, augment)
        self.save_hyperparameters(
            ignore=["encoder", "head", "optimizer", "scheduler", "backbone", "augment"]
        )
        self.loss = HomoscedasticPoseLoss(s_x, s_q, learn_loss_weights)
        self.lr, self.lr_step, self.lr_gamma, self.min_std = lr, lr_step, lr_gamma, min_std
        self.register_buffer("t_mean", torch.zeros(3))
        self.register_buffer("t_std", torch.ones(3))
        self.register_buffer("stats_ready", torch.tensor(False))
        self.storeys = int(getattr(head, "storeys", 0) or 0)
        if storey_weight < 0:
            raise ValueError(f"storey_weight must be >= 0, got {storey_weight}")
        self.storey_weight, self.storey_anchor = float(storey_weight), bool(storey_anchor)
        self.register_buffer("storey_z", torch.zeros(self.storeys))
        self.register_buffer("storey_ready", torch.tensor(not (self.storeys and storey_anchor)))
        if translation_mean is not None or translation_std is not None:
            if translation_mean is None or translation_std is None:
                raise ValueError("give both translation_mean and translation_std, or neither")
            self.set_translation_stats(
                torch.tensor(translation_mean), torch.tensor(translation_std)
            )
        # validation / test pose errors (torchmetrics: all ranks' frames before the medians)
        self.pose_metric = PoseErrorMetric()

    # ----------------------------------------------------------------- normalisation
    def set_translation_stats(self, mean: Tensor, std: Tensor) -> None:
        """Set the translation normalisation (``(3,)`` mean and standard deviation)."""
        if mean.shape != (3,) or std.shape != (3,):
            raise ValueError(
                f"translation mean/std must be (3,), got {tuple(mean.shape)}, {tuple(std.shape)}"
            )
        self.t_mean.copy_(mean.float())
        self.t_std.copy_(std.float().clamp_min(self.min_std))
        self.stats_ready.fill_(True)

    def set_storey_heights(self, heights: Tensor) -> None:
        """Set the mean training height (metres) of each storey, ``(storeys,)``.

        Raises:
            ValueError: the shape is not ``(storeys,)`` or a storey has no height (NaN: no
                training frame on it).
        """
        if heights.shape != (self.storeys,):
            raise ValueError(
                f"storey heights must be ({self.storeys},), one per storey logit of the head, "
                f"got {tuple(heights.shape)}"
            )
        missing = torch.isnan(heights).nonzero().flatten().tolist()
        if missing:
            raise ValueError(
                f"storeys {missing} have no training frames, so no height to anchor on; train on "
                "every storey or use storey_anchor=False"
            )
        self.storey_z.copy_(heights.float())
        self.storey_ready.fill_(True)

    def _from_datamodule(self, method: str, needs: str, fix: str) -> Any:
        """The training datamodule's ``method``, or a clear error saying what is missing."""
        dm = getattr(self.trainer, "datamodule", None)
        if dm is None or not hasattr(dm, method):
            raise ValueError(
                f"{type(self).__name__} needs {needs}: {fix}, or train with a datamodule that "
                f"has {method}()"
            )
        return getattr(dm, method)

    def setup(self, stage: str) -> None:
        if not bool(self.storey_ready) and self._trainer is not None:
            heights = self._from_datamodule(
                "storey_heights",
                "the storeys' heights (storey_anchor)",
                "call set_storey_heights()",
            )
            self.set_storey_heights(heights(self.storeys))
        if not bool(self.stats_ready) and self._trainer is not None:
            stats = self._from_datamodule(
                "pose_statistics",
                "translation statistics",
                "pass translation_mean and translation_std",
            )
            self.set_translation_stats(*stats())
        super().setup(stage)

    # ----------------------------------------------------------------- prediction
    def translation(
        self, t_norm: Tensor, logits: Tensor | None = None, storey: Tensor | None = None
    ) -> Tensor:
        """Metric positions from the head's outputs.

        Args:
            t_norm: the normalised translation output ``(B, 3)``.
            logits: the storey logits ``(B, storeys)``, if the head has them.
            storey: storeys to anchor the height on (training: the true ones); ``None``
                takes the most likely storey of ``logits``.
        """
        t = t_norm * self.t_std + self.t_mean
        if logits is None or not self.storey_anchor:
            return t
        k = logits.argmax(-1) if storey is None else storey.long()
        z = self.storey_z[k] + t_norm[:, 2]
        return torch.cat([t[:, :2], z[:, None].to(t.dtype)], 1)

    def pose_from_output(
        self, t_norm: Tensor, logq: Tensor, logits: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """Metric positions and unit quaternions (``w >= 0``) from the head's outputs."""
        q = quat_hemisphere(quat_normalize(quat_exp(logq)))
        return self.translation(t_norm, logits), q

    def predict_pose(self, batch: dict[str, Any]) -> tuple[Tensor, Tensor]:
        """``(B, 3)`` positions and ``(B, 4)`` quaternions for a batch (images or latents)."""
        return self.pose_from_output(*self.head(self.latent(batch)))

    def _storey_labels(self, batch: dict[str, Any]) -> Tensor:
        if "floor" not in batch:
            raise KeyError("a head with storey logits needs the batch's 'floor' labels")
        floor = batch["floor"].long()
        bad = floor[(floor < 0) | (floor >= self.storeys)]
        if bad.numel():
            raise ValueError(
                f"floor label {int(bad[0])} is outside the head's {self.storeys} storeys "
                f"(0..{self.storeys - 1})"
            )
        return floor

    # ----------------------------------------------------------------- steps
    def compute_loss(self, batch: dict[str, Any], stage: str) -> Tensor:
        out = self.head(self.latent(batch))
        t_norm, logq = out[0], out[1]
        logits = out[2].float() if self.storeys else None
        storey = self._storey_labels(batch) if self.storeys else None
        # The head predicts normalised positions; L_t is measured in metres, the scale for
        # which Kendall's s_x = 0, s_q = -3 initialisation balances the two terms. With the
        # storey term the height is anchored on the true storey here, the predicted one below.
        t_metric = self.translation(t_norm, logits, storey)
        target_q = quat_log(batch["quaternion"].float())
        total, l_t, l_q = self.loss(t_metric, logq, batch["translation"].float(), target_q)
        if logits is not None and storey is not None:
            l_s = F.cross_entropy(logits, storey)
            total = total + self.storey_weight * l_s
            on = stage == "train"
            b = t_norm.shape[0]
            self.log(
                f"{stage}/loss_storey", l_s.detach(), on_step=on, on_epoch=not on, batch_size=b
            )
            acc = (logits.detach().argmax(-1) == storey).float().mean()
            self.log(f"{stage}/storey_acc", acc, on_step=on, on_epoch=not on, batch_size=b)
        if not bool(torch.isfinite(total.detach())):
            raise FloatingPointError(f"non-finite pose loss at step {self.global_step} ({stage})")
        b = t_norm.shape[0]
        on_step = stage == "train"
        self.log(
            f"{stage}/loss",
            total.detach(),
            on_step=on_step,
            on_epoch=not on_step,
            batch_size=b,
            prog_bar=True,
        )
        self.log(
            f"{stage}/loss_t", l_t.detach(), on_step=on_step, on_epoch=not on_step, batch_size=b
        )
        self.log(
            f"{stage}/loss_q", l_q.detach(), on_step=on_step, on_epoch=not on_step, batch_size=b
        )
        if stage == "train":
            self.log("train/s_x", self.loss.s_x.detach(), on_step=True, batch_size=b)
            self.log("train/s_q", self.loss.s_q.detach(), on_step=True, batch_size=b)
        else:
            t, q = self.pose_from_output(
                t_norm.detach(), logq.detach(), None if logits is None else logits.detach()
            )
            self.pose_metric.update(t, q, batch["translation"].float(), batch["quaternion"].float())
        return total

    def _log_errors(self, stage: str) -> None:
        if self.pose_metric.update_count == 0:
            return
        s = self.pose_metric.compute().summary()
        self.pose_metric.reset()
        for key in ("median_t", "mean_t", "median_t2d", "median_rot"):
            self.log(f"{stage}/{key}", s[key], prog_bar=key == "median_t")

    def on_validation_epoch_end(self) -> None:
        self._log_errors("val")

    def on_test_epoch_end(self) -> None:
        self._log_errors("test")

    def predict_step(self, batch: dict[str, Any], batch_idx: int) -> dict[str, Tensor]:
        t, q = self.predict_pose(batch)
        return {"translation": t, "quaternion": q}

    # ----------------------------------------------------------------- optimisation
    def default_optimizer(self, params: Any) -> torch.optim.Optimizer:
        """Adam at ``lr`` (1e-4)."""
        return torch.optim.Adam(params, lr=self.lr)

    def default_scheduler(self, optimizer: torch.optim.Optimizer) -> Any:
        """StepLR: multiply the learning rate by ``lr_gamma`` every ``lr_step`` epochs."""
        return torch.optim.lr_scheduler.StepLR(
            optimizer, step_size=self.lr_step, gamma=self.lr_gamma
        )


@register("downstream_task", "posenet")
class PoseNetTask(PoseRegressionTask):
    """PoseNet (Kendall et al.): a ResNet-style CNN regressing poses, trained end to end.

    The paper fine-tunes an ImageNet ResNet; no pretrained weights can be downloaded here, so
    the backbone trains from scratch unless ``weights`` names a state-dict file (read with
    ``torch.load(weights_only=True)``).

    Args:
        backbone: the CNN; ``None`` builds a :class:`ResNetBackbone` with default widths.
        weights: optional state dict of the backbone (a plain ``state_dict`` or a Lightning
            checkpoint whose keys start with ``encoder.``).
        hidden: width of the regression layer after global pooling.
        dropout: dropout before the output layer.
        s_x: initial translation log-variance.
        s_q: initial rotation log-variance.
        translation_mean: see :class:`PoseRegressionTask`.
        translation_std: see :class:`PoseRegressionTask`.
        min_std: floor of the translation standard deviation.
        lr: Adam learning rate.
        lr_step: epochs between learning-rate halvings.
        lr_gamma: StepLR factor.
        augment: train-time augmentation of the images (e.g.
            :class:`~blindkit.downstream.PoseAugmentation`).
        storeys: storey logits of the head (0: the paper's PoseNet; see the storey term of
            :class:`PoseRegressionTask`).
        storey_weight: weight of the storey cross-entropy.
        storey_anchor: anchor the height on the most likely storey.
    """

    def __init__(
        self,
        backbone: ResNetBackbone | None = None,
        weights: str | None = None,
        hidden: int = 1024,
        dropout: float = 0.5,
        s_x: float = 0.0,
        s_q: float = -3.0,
        translation_mean: list[float] | None = None,
        translation_std: list[float] | None = None,
        min_std: float = 0.5,
        lr: float = 1e-4,
        lr_step: int = 30,
        lr_gamma: float = 0.5,
        augment: nn.Module | None = None,
        storeys: int = 0,
        storey_weight: float = 10.0,
        storey_anchor: bool = True,
    ) -> None:
        net = backbone if backbone is not None else ResNetBackbone()
        if weights is not None:
            load_backbone_weights(net, weights)
        head = PoseHead(
            net.out_channels, convs=0, pool=1, hidden=hidden, dropout=dropout, storeys=storeys
        )
        super().__init__(
            net,
            head,
            s_x=s_x,
            s_q=s_q,
            translation_mean=translation_mean,
            translation_std=translation_std,
            min_std=min_std,
            lr=lr,
            lr_step=lr_step,
            lr_gamma=lr_gamma,
            freeze_encoder=False,
            augment=augment,
            storey_weight=storey_weight,
            storey_anchor=storey_anchor,
        )


def load_backbone_weights(net: nn.Module, path: str | Path) -> None:
    """Load a backbone state dict from ``path`` with ``weights_only=True``.

    Raises:
        CheckpointError: the file is missing, unreadable, or its keys do not fit ``net``.
    """
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"PoseNet weights file {p} does not exist")
    try:
        state = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(
            f"cannot read PoseNet weights {p}: {type(exc).__name__}: {exc}"
        ) from exc
    if isinstance(state, dict) and "state_dict" in state:
        state = {
            k[len("encoder.") :]: v
            for k, v in state["state_dict"].items()
            if k.startswith("encoder.")
        }
    if not isinstance(state, dict):
        raise CheckpointError(f"{p} does not hold a state dict")
    try:
        net.load_state_dict(state)
    except RuntimeError as exc:
        raise CheckpointError(f"{p}: weights do not fit the PoseNet backbone: {exc}") from exc
