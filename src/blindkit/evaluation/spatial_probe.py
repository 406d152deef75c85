"""A spatial probe on frozen latents: can a small convolutional reader tell ``e_c`` from ``e_c'``?

The linear probe (:mod:`~blindkit.evaluation.probe`) reads per-channel spatial means and
maxima. A pasted person covers a few cells of a 16x16 grid: it moves a channel's mean by a
few percent and its maximum not at all unless its codes are the most extreme ones, so on
COCO the linear probe is at chance even for the non-blind latent, where the object plainly
is. An instrument that cannot see the object where it is cannot show that a blind encoder
hides it.

This probe reads the spatial latent ``(B, C, h, w)`` itself. :class:`SpatialProbe` is a
small fully convolutional classifier, ``1x1 conv -> ReLU -> 3x3 conv -> ReLU -> 1x1 conv``
to a map of per-cell logits, read out by a log-sum-exp over space (a soft maximum: "is the
object anywhere?"). It is translation-equivariant up to the read-out, so it learns what an
object's cells look like wherever the object was pasted, from a few hundred pairs.

It is trained with AdamW (weight decay) on the training pairs, both arms of a pair in one
mini-batch, with early stopping on an inner validation split of the training groups (its
best weights are kept), and scored on the held-out pairs. The held-out / training split is
the linear probe's own (:func:`~blindkit.evaluation.probe._grouped_split` on the same
features): pair twins and pairs that share a clean latent (one background pasted several
times) stay on one side, and with ``split_on`` equal to the linear probe's pooling both
probes are scored on the very same held-out pairs. The inner validation split groups the
same way. Accuracy is reported with the same Wilson interval; with identical arms every
held-out pair gets one right and one wrong: exactly 50%.

Everything is seeded (weights, shuffling, splits) and runs on the CPU by default: a few
seconds for ~400 pairs of ``64 x 16 x 16`` latents.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchmetrics import Metric

from blindkit.evaluation.probe import (
    Pooling,
    ProbeResult,
    _correct,
    _grouped_split,
    check_pairs,
    probe_features,
    wilson_interval,
)

__all__ = [
    "SPATIAL_FEATURES",
    "SpatialProbe",
    "SpatialProbeLatents",
    "SpatialProbeResult",
    "spatial_probe_split",
    "train_spatial_probe",
]

#: The ``features`` name recorded by the spatial probe.
SPATIAL_FEATURES = "spatial"

#: Fewer training pairs than this: no inner validation split, a fixed number of epochs.
_MIN_PAIRS_FOR_VALIDATION = 10


class SpatialProbe(nn.Module):
    """A fully convolutional clean-vs-overlaid classifier of ``(B, C, h, w)`` latents.

    ``1x1 conv (C -> hidden) -> ReLU -> 3x3 conv (hidden -> hidden) -> ReLU -> 1x1 conv
    (hidden -> 1)`` gives one logit per cell; the image's logit is their log-sum-exp minus
    ``log(h * w)``, a soft maximum over space (``> 0`` reads "overlaid").

    Args:
        in_channels: channels ``C`` of the latent.
        hidden: width of the hidden layers.
    """

    def __init__(self, in_channels: int, hidden: int = 32) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(in_channels, hidden, 1),
            nn.ReLU(),
            nn.Conv2d(hidden, hidden, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(hidden, 1, 1),
        )

    def logit_map(self, z: Tensor) -> Tensor:
        """Per-cell logits, ``(B, 1, h, w)``."""
        out: Tensor = self.net(z)
        return out

    def forward(self, z: Tensor) -> Tensor:
        """One logit per latent, ``(B,)``."""
        cells = self.logit_map(z).flatten(1)
        return torch.logsumexp(cells, 1) - math.log(cells.shape[1])


@dataclass
class SpatialProbeResult(ProbeResult):
    """Held-out accuracy of the spatial probe: the fields of :class:`ProbeResult`, and more.

    Attributes:
        epochs: epochs trained (the best epoch on the inner validation split, whose weights
            were kept; the full budget when there was no validation split).
    """

    epochs: int


def spatial_probe_split(
    clean: Tensor,
    test_fraction: float = 0.5,
    val_fraction: float = 0.2,
    seed: int = 0,
    split_on: Pooling = "mean-max",
) -> tuple[Tensor, Tensor, Tensor]:
    """Held-out, training and inner validation pair indices of the spatial probe.

    The held-out / training split is the linear probe's: :func:`_grouped_split` of the
    clean latents' :func:`probe_features` (``split_on``), with the same ``seed``. The inner
    validation pairs are whole groups of the training pairs, by the same rule (seed
    ``seed + 1``); below 10 training pairs there are none.

    Args:
        clean: ``(N, C, h, w)`` latents ``e_c``.
        test_fraction: fraction of pairs held out.
        val_fraction: fraction of the training pairs kept for early stopping.
        seed: seed of the split.
        split_on: the features whose identical rows group pairs.

    Returns:
        ``(test, fit, val)`` index tensors into the pairs; ``fit`` and ``val`` together are
        the training pairs.
    """
    keys = probe_features(clean, split_on)
    test, train = _grouped_split(keys, test_fraction, seed)
    if len(train) < _MIN_PAIRS_FOR_VALIDATION or val_fraction <= 0:
        return test, train, train[:0]
    val, fit = _grouped_split(keys[train], val_fraction, seed + 1)
    return test, train[fit], train[val]


def _standardise(train: Tensor) -> tuple[Tensor, Tensor]:
    """Per-channel mean and std of training latents, ``(1, C, 1, 1)`` each."""
    mean = train.mean((0, 2, 3), keepdim=True)
    std = train.std((0, 2, 3), keepdim=True).clamp_min(1e-6)
    return mean, std


def _stack(clean: Tensor, overlay: Tensor, idx: Tensor) -> tuple[Tensor, Tensor]:
    x = torch.cat([clean[idx], overlay[idx]])
    y = torch.cat([torch.zeros(len(idx)), torch.ones(len(idx))])
    return x, y


@torch.no_grad()
def _logits(model: SpatialProbe, x: Tensor, batch: int = 256) -> Tensor:
    if len(x) == 0:
        return torch.zeros(0)
    return torch.cat([model(x[i : i + batch]) for i in range(0, len(x), batch)])


def _fit(
    model: SpatialProbe,
    clean: Tensor,
    overlay: Tensor,
    fit_idx: Tensor,
    val_idx: Tensor,
    epochs: int,
    patience: int,
    lr: float,
    weight_decay: float,
    batch_pairs: int,
    generator: torch.Generator,
) -> int:
    """Train ``model`` in place; returns the epochs behind the weights it ends with."""
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    x_val, y_val = _stack(clean, overlay, val_idx)
    best_loss, best_epoch = math.inf, epochs
    best_state: dict[str, Tensor] | None = None
    for epoch in range(1, epochs + 1):
        model.train()
        order = fit_idx[torch.randperm(len(fit_idx), generator=generator)]
        for i in range(0, len(order), batch_pairs):
            x, y = _stack(clean, overlay, order[i : i + batch_pairs])  # both arms together
            loss = F.binary_cross_entropy_with_logits(model(x), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
        if len(val_idx) == 0:
            continue
        model.eval()
        val_loss = float(F.binary_cross_entropy_with_logits(_logits(model, x_val), y_val))
        if val_loss < best_loss - 1e-4:
            best_loss, best_epoch = val_loss, epoch
            best_state = copy.deepcopy(model.state_dict())
        elif epoch - best_epoch >= patience:
            break
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    return best_epoch


def train_spatial_probe(
    clean: Tensor,
    overlay: Tensor,
    test_fraction: float = 0.5,
    seed: int = 0,
    hidden: int = 32,
    epochs: int = 80,
    patience: int = 15,
    lr: float = 2e-3,
    weight_decay: float = 1e-2,
    batch_pairs: int = 16,
    val_fraction: float = 0.2,
    confidence: float = 0.95,
    split_on: Pooling = "mean-max",
) -> SpatialProbeResult:
    """Train :class:`SpatialProbe` to tell clean from overlaid latents; score held-out pairs.

    Latents are standardised per channel with training statistics. Training runs at most
    ``epochs`` epochs and stops when the inner validation loss has not improved for
    ``patience`` epochs, keeping the best weights. The global RNG is left untouched.

    Args:
        clean: ``(N, C, h, w)`` latents ``e_c`` (row ``i`` pairs with ``overlay[i]``).
        overlay: ``(N, C, h, w)`` latents ``e_c'``.
        test_fraction: fraction of pairs held out (whole groups, as the linear probe).
        seed: seed of the splits, the initial weights and the shuffling.
        hidden: width of the probe's hidden layers.
        epochs: most training epochs (each sees every training pair once).
        patience: epochs without a better validation loss before stopping.
        lr: AdamW learning rate.
        weight_decay: AdamW (decoupled) weight decay.
        batch_pairs: pairs per mini-batch (``2 * batch_pairs`` latents).
        val_fraction: fraction of the training pairs kept for early stopping.
        confidence: level of the Wilson interval.
        split_on: the features that group pairs (:func:`spatial_probe_split`); the linear
            probe's pooling gives both probes the same held-out pairs.

    Raises:
        ValueError: fewer than 4 pairs, or shapes that do not pair up.
    """
    check_pairs(clean, overlay, "(N, C, h, w)", "latents")
    clean, overlay = clean.detach().float().cpu(), overlay.detach().float().cpu()
    test_idx, fit_idx, val_idx = spatial_probe_split(
        clean, test_fraction, val_fraction, seed, split_on
    )
    train_idx = torch.cat([fit_idx, val_idx])
    mean, std = _standardise(torch.cat([clean[train_idx], overlay[train_idx]]))
    clean, overlay = (clean - mean) / std, (overlay - mean) / std
    g = torch.Generator().manual_seed(seed)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = SpatialProbe(clean.shape[1], hidden)
    with torch.enable_grad():
        trained = _fit(
            model,
            clean,
            overlay,
            fit_idx,
            val_idx,
            epochs,
            patience,
            lr,
            weight_decay,
            batch_pairs,
            g,
        )
    x_te, y_te = _stack(clean, overlay, test_idx)
    x_tr, y_tr = _stack(clean, overlay, train_idx)
    correct, n_test = _correct(_logits(model, x_te), y_te)
    train_correct, n_train = _correct(_logits(model, x_tr), y_tr)
    lo, hi = wilson_interval(correct, n_test, confidence)
    return SpatialProbeResult(
        accuracy=correct / n_test,
        ci_low=lo,
        ci_high=hi,
        confidence=confidence,
        correct=correct,
        n_test=n_test,
        n_train=n_train,
        train_accuracy=train_correct / n_train,
        features=SPATIAL_FEATURES,
        epochs=trained,
    )


class SpatialProbeLatents(Metric):
    """The latents ``e_c`` and ``e_c'`` themselves, gathered over batches (and DDP ranks).

    Row ``i`` of the clean latents pairs with row ``i`` of the overlaid ones; :meth:`compute`
    returns both as ``(N, C, h, w)`` tensors, :meth:`fit` trains and scores the spatial
    probe on them. Whole latents are kept (``4 C h w`` bytes per image and arm).

    Args:
        kwargs: ``torchmetrics.Metric`` options.
    """

    is_differentiable = False
    full_state_update = False
    higher_is_better: bool | None = None
    clean: list[Tensor]
    overlay: list[Tensor]

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.add_state("clean", default=[], dist_reduce_fx="cat")
        self.add_state("overlay", default=[], dist_reduce_fx="cat")

    def update(self, latent_clean: Tensor, latent_overlay: Tensor) -> None:
        """Add the ``(B, C, h, w)`` latents of one batch of pairs."""
        self.clean.append(latent_clean.detach().float())
        self.overlay.append(latent_overlay.detach().float())

    def compute(self) -> tuple[Tensor, Tensor]:
        """``(clean, overlay)`` latents, ``(N, C, h, w)`` each (``N = 0`` before any update)."""
        return _latents(self.clean), _latents(self.overlay)

    def fit(self, **kwargs: Any) -> SpatialProbeResult:
        """:func:`train_spatial_probe` on the gathered latents (keyword arguments passed on)."""
        clean, overlay = self.compute()
        return train_spatial_probe(clean.cpu(), overlay.cpu(), **kwargs)


def _latents(state: list[Tensor] | Tensor) -> Tensor:
    if isinstance(state, Tensor):  # after a DDP sync: the batches concatenated
        return state
    if state:
        return torch.cat(state)
    return torch.zeros(0, 0, 0, 0)
