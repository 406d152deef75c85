"""A linear probe on frozen latents: can anything linear tell ``e_c`` from ``e_c'``?

The paper shows blindness by decoding. A user asking "is it *really* blind?" also wants to
know whether the latent still carries the object in a form a downstream head could read.
This probe trains logistic regression (in torch, full-batch L-BFGS with an L2 penalty) to
label latents as clean (0) or overlaid (1), and reports its accuracy on held-out pairs with
a Wilson confidence interval. 50% means the probe cannot tell the two apart (blind to a
linear reader); 100% means the object is plainly in the latent.

Pairs stay together: ``e_c`` and ``e_c'`` of one image are both in the training split or
both in the held-out split, so the probe is never tested on the twin of a training sample.
With identical latents each held-out pair gets one right and one wrong: exactly 50%.

Backgrounds stay together too: an overlay set pastes objects onto the same held-out
background several times, and those pairs share one clean latent. They are grouped by that
clean latent (identical rows) and each group lies wholly in the training or the held-out
split; otherwise the probe could memorise the few clean latents and call everything else
overlaid, reporting leakage where there is only repetition.

The features are gathered by :class:`ProbeFeatures`, a ``torchmetrics.Metric`` with list
states (``"cat"``), so they accumulate over batches and synchronise across DDP ranks; the
held-out and training accuracies are counted by torchmetrics' ``BinaryStatScores``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from statistics import NormalDist
from typing import Any, Literal

import torch
import torch.nn.functional as F
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.classification import BinaryStatScores

from blindkit.evaluation.metrics import cat_state

__all__ = [
    "ProbeFeatures",
    "ProbeResult",
    "probe_features",
    "train_linear_probe",
    "wilson_interval",
]

Pooling = Literal["mean-max", "flatten"]


def check_pairs(clean: Tensor, overlay: Tensor, layout: str, what: str) -> int:
    """The number of pairs of a probe's inputs, after checking that they pair up.

    Args:
        clean: ``e_c``'s features or latents.
        overlay: ``e_c'``'s, of the same shape.
        layout: the expected layout, ``"(N, F)"`` or ``"(N, C, h, w)"`` (its rank is checked).
        what: ``"features"`` or ``"latents"``, for the message.

    Raises:
        ValueError: shapes that differ or have another rank, or fewer than 4 pairs.
    """
    if clean.shape != overlay.shape or clean.ndim != layout.count(",") + 1:
        raise ValueError(
            f"clean and overlay {what} must both be {layout}, got {tuple(clean.shape)} and "
            f"{tuple(overlay.shape)}"
        )
    n = int(clean.shape[0])
    if n < 4:
        raise ValueError(f"the probe needs at least 4 pairs, got {n}")
    return n


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion.

    Args:
        successes: correct predictions.
        n: trials (``> 0``).
        confidence: two-sided confidence level.

    Returns:
        ``(low, high)`` in ``[0, 1]``.
    """
    if n <= 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n > 0, got {successes}/{n}")
    z = NormalDist().inv_cdf(1 - (1 - confidence) / 2)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * (p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5
    return max(0.0, centre - half), min(1.0, centre + half)


def probe_features(latent: Tensor, pooling: Pooling = "mean-max") -> Tensor:
    """Features of ``(B, C, h, w)`` latents for the probe.

    Args:
        latent: the frozen latent ``e``.
        pooling: ``"mean-max"``, per-channel spatial mean and max (``2C`` features,
            position-invariant: an object anywhere shifts them); ``"flatten"``, the whole
            latent (``C*h*w`` features, position-specific, needs many more pairs).
    """
    z = latent.detach().float().flatten(2)
    if pooling == "mean-max":
        return torch.cat([z.mean(2), z.amax(2)], 1)
    if pooling == "flatten":
        return z.flatten(1)
    raise ValueError(f"pooling must be 'mean-max' or 'flatten', got {pooling!r}")


class ProbeFeatures(Metric):
    """The probe's features of ``e_c`` and ``e_c'``, gathered over batches (and DDP ranks).

    Row ``i`` of the clean features pairs with row ``i`` of the overlaid ones; :meth:`compute`
    returns both as ``(N, F)`` tensors, :meth:`fit` trains and scores the probe on them.

    Args:
        pooling: the features of :func:`probe_features`.
        kwargs: ``torchmetrics.Metric`` options.
    """

    is_differentiable = False
    full_state_update = False
    higher_is_better: bool | None = None
    clean: list[Tensor]
    overlay: list[Tensor]

    def __init__(self, pooling: Pooling = "mean-max", **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.pooling: Pooling = pooling
        self.add_state("clean", default=[], dist_reduce_fx="cat")
        self.add_state("overlay", default=[], dist_reduce_fx="cat")

    def update(self, latent_clean: Tensor, latent_overlay: Tensor) -> None:
        """Add the ``(B, C, h, w)`` latents of one batch of pairs."""
        self.clean.append(probe_features(latent_clean, self.pooling))
        self.overlay.append(probe_features(latent_overlay, self.pooling))

    def compute(self) -> tuple[Tensor, Tensor]:
        """``(clean, overlay)`` features, ``(N, F)`` each (``N = 0`` before any update)."""
        return _rows(self.clean), _rows(self.overlay)

    def fit(self, **kwargs: Any) -> ProbeResult:
        """:func:`train_linear_probe` on the gathered features (keyword arguments passed on)."""
        clean, overlay = self.compute()
        return train_linear_probe(clean.cpu(), overlay.cpu(), features=self.pooling, **kwargs)


def _rows(state: list[Tensor] | Tensor) -> Tensor:
    if isinstance(state, list) and state:
        return torch.cat(state)
    if isinstance(state, Tensor) and state.ndim == 2:
        return state
    return cat_state(state).reshape(0, 0)


def _correct(logits: Tensor, target: Tensor) -> tuple[int, int]:
    """Correct predictions (``logit > 0`` is "overlaid") and trials, by ``BinaryStatScores``."""
    stats = BinaryStatScores(validate_args=False)
    stats.update((logits > 0).long(), target.long())
    tp, fp, tn, fn, _ = (int(v) for v in stats.compute())
    return tp + tn, tp + fp + tn + fn


@dataclass
class ProbeResult:
    """Held-out accuracy of the probe.

    Attributes:
        accuracy: correct / n_test on held-out latents (both arms of each held-out pair).
        ci_low: lower end of the Wilson interval.
        ci_high: upper end.
        confidence: the interval's confidence level.
        correct: correct held-out predictions.
        n_test: held-out latents (2 per held-out pair).
        n_train: training latents.
        train_accuracy: accuracy on the training latents (a probe that cannot fit even
            these says the features carry nothing linear).
        features: the pooling of :func:`probe_features`.
    """

    accuracy: float
    ci_low: float
    ci_high: float
    confidence: float
    correct: int
    n_test: int
    n_train: int
    train_accuracy: float
    features: str

    def as_dict(self) -> dict[str, float | int | str]:
        """JSON-ready dict."""
        return asdict(self)


def _fit(x: Tensor, y: Tensor, l2: float, max_iter: int) -> tuple[Tensor, Tensor]:
    w = torch.zeros(x.shape[1], dtype=x.dtype, requires_grad=True)
    b = torch.zeros((), dtype=x.dtype, requires_grad=True)
    opt = torch.optim.LBFGS(
        [w, b], lr=1.0, max_iter=max_iter, line_search_fn="strong_wolfe", tolerance_grad=1e-9
    )

    def closure() -> Tensor:
        opt.zero_grad()
        loss = F.binary_cross_entropy_with_logits(x @ w + b, y) + l2 * w.pow(2).sum()
        loss.backward()
        return loss

    with torch.enable_grad():
        opt.step(closure)
    return w.detach(), b.detach()


def _grouped_split(clean: Tensor, test_fraction: float, seed: int) -> tuple[Tensor, Tensor]:
    """Held-out and training pair indices; pairs with identical clean rows share a side."""
    n = clean.shape[0]
    g = torch.Generator().manual_seed(seed)
    groups = torch.unique(clean, dim=0, return_inverse=True)[1]
    n_groups = int(groups.max()) + 1
    want = min(n - 2, max(1, round(n * test_fraction)))
    if n_groups < 2 or n_groups == n:  # one clean image, or all distinct: a pair split
        perm = torch.randperm(n, generator=g)
        return perm[:want], perm[want:]
    sizes = torch.bincount(groups, minlength=n_groups)
    order = torch.randperm(n_groups, generator=g)
    # the fewest whole groups, in random order, that reach the wanted held-out size; at
    # least one group on each side
    take = int((sizes[order].cumsum(0) < want).sum()) + 1
    take = min(max(take, 1), n_groups - 1)
    is_test = torch.zeros(n_groups, dtype=torch.bool)
    is_test[order[:take]] = True
    mask = is_test[groups]
    return mask.nonzero().flatten(), (~mask).nonzero().flatten()


def train_linear_probe(
    clean: Tensor,
    overlay: Tensor,
    test_fraction: float = 0.5,
    seed: int = 0,
    l2: float = 1e-2,
    max_iter: int = 200,
    confidence: float = 0.95,
    features: str = "mean-max",
) -> ProbeResult:
    """Train logistic regression to tell clean from overlaid latents; score held-out pairs.

    Args:
        clean: ``(N, F)`` features of ``e_c`` (row ``i`` pairs with ``overlay[i]``).
        overlay: ``(N, F)`` features of ``e_c'``.
        test_fraction: fraction of pairs held out (at least one pair); whole groups of pairs
            that share a clean latent are held out together, so the fraction is approximate.
        seed: seed of the pair split.
        l2: L2 penalty on the weights (features are standardised with training statistics).
        max_iter: L-BFGS iterations.
        confidence: level of the Wilson interval.
        features: name of the features, recorded in the result.

    Raises:
        ValueError: fewer than 4 pairs, or shapes that do not pair up.
    """
    check_pairs(clean, overlay, "(N, F)", "features")
    test_idx, train_idx = _grouped_split(clean, test_fraction, seed)

    def stack(idx: Tensor) -> tuple[Tensor, Tensor]:
        x = torch.cat([clean[idx], overlay[idx]]).double()
        y = torch.cat([torch.zeros(len(idx)), torch.ones(len(idx))]).double()
        return x, y

    x_tr, y_tr = stack(train_idx)
    x_te, y_te = stack(test_idx)
    mean, std = x_tr.mean(0), x_tr.std(0).clamp_min(1e-6)
    x_tr, x_te = (x_tr - mean) / std, (x_te - mean) / std
    w, b = _fit(x_tr, y_tr, l2, max_iter)
    correct, n_test = _correct(x_te @ w + b, y_te)
    train_correct, n_train = _correct(x_tr @ w + b, y_tr)
    train_acc = train_correct / n_train
    lo, hi = wilson_interval(correct, n_test, confidence)
    return ProbeResult(
        accuracy=correct / len(y_te),
        ci_low=lo,
        ci_high=hi,
        confidence=confidence,
        correct=correct,
        n_test=len(y_te),
        n_train=len(y_tr),
        train_accuracy=train_acc,
        features=features,
    )
