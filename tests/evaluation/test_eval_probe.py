from __future__ import annotations

import pytest
import torch

from blindkit.evaluation.probe import (
    _grouped_split,
    probe_features,
    train_linear_probe,
    wilson_interval,
)


def test_wilson_interval_known_values() -> None:
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4)
    assert hi == pytest.approx(0.9433, abs=1e-4)
    assert wilson_interval(0, 20)[0] == 0.0 and wilson_interval(20, 20)[1] == 1.0
    assert wilson_interval(50, 100, confidence=0.99)[0] < wilson_interval(50, 100)[0]
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(11, 10)


def _latents(n: int, seed: int) -> torch.Tensor:
    return torch.randn(n, 8, 4, 4, generator=torch.Generator().manual_seed(seed))


def _with_object(clean: torch.Tensor, seed: int) -> torch.Tensor:
    """Paste an 'object code' (+3 on channel 0) into a random 2x2 block of each latent."""
    g = torch.Generator().manual_seed(seed)
    out = clean.clone()
    for i in range(len(out)):
        y, x = (int(v) for v in torch.randint(0, 3, (2,), generator=g))
        out[i, 0, y : y + 2, x : x + 2] += 3.0
    return out


@pytest.mark.parametrize("pooling", ["mean-max", "flatten"])
def test_probe_separates_latents_that_differ(pooling: str) -> None:
    clean = _latents(60, 0)
    over = _with_object(clean, 1)
    res = train_linear_probe(
        probe_features(clean, pooling),  # type: ignore[arg-type]
        probe_features(over, pooling),  # type: ignore[arg-type]
        features=pooling,
        test_fraction=0.3,
    )
    assert res.accuracy >= 0.95
    assert res.ci_low > 0.5  # "not blind", with confidence
    assert res.n_test == 2 * 18 and res.n_train == 2 * 42  # pairs split 30 / 70


def test_probe_is_at_chance_on_identical_latents() -> None:
    clean = probe_features(_latents(40, 2))
    res = train_linear_probe(clean, clean.clone())
    assert res.accuracy == pytest.approx(0.5)  # each held-out pair: one right, one wrong
    assert res.ci_low < 0.5 < res.ci_high


def test_probe_is_near_chance_when_both_arms_come_from_one_distribution() -> None:
    # x_c' latents differ from x_c but are drawn from the same distribution: nothing to read.
    clean = _latents(80, 3)
    over = _latents(80, 4)
    res = train_linear_probe(probe_features(clean), probe_features(over))
    assert 0.25 <= res.accuracy <= 0.75
    assert res.ci_low <= 0.5 <= res.ci_high


def test_probe_needs_pairs() -> None:
    x = torch.randn(3, 4)
    with pytest.raises(ValueError, match="at least 4 pairs"):
        train_linear_probe(x, x)
    with pytest.raises(ValueError, match=r"\(N, F\)"):
        train_linear_probe(torch.randn(5, 4), torch.randn(5, 3))


def test_pairs_of_one_background_stay_on_one_side() -> None:
    """An overlay set pastes onto each held-out background several times: those pairs share
    a clean latent and must not be split between training and held-out data."""
    backgrounds = torch.randn(7, 5, generator=torch.Generator().manual_seed(0))
    group = torch.arange(60) % 7
    clean = backgrounds[group]
    for seed in range(5):
        test, train = _grouped_split(clean, 0.5, seed)
        assert len(test) + len(train) == 60 and len(test) > 0 and len(train) > 0
        assert not set(group[test].tolist()) & set(group[train].tolist())
    # distinct clean rows: an ordinary pair split of the requested size
    test, train = _grouped_split(torch.randn(60, 5), 0.5, 0)
    assert len(test) == 30 and len(train) == 30
