"""The spatial probe: it sees a small object the linear probe misses, and nothing else.

Margins were checked at data and probe seeds 0-7 (and the file under ``SEED_SHIFT=1..3``,
which moves the probe's initial weights): the pasted square gave 0.985-1.000 held-out
accuracy against 0.72-0.82 for the linear probe; the background trap 0.38-0.50 grouped,
0.93-0.98 when pairs of one background were split.
"""

from __future__ import annotations

import pytest
import torch

from blindkit.evaluation import probe as probe_module
from blindkit.evaluation import spatial_probe as spatial_module
from blindkit.evaluation.probe import _grouped_split, probe_features, train_linear_probe
from blindkit.evaluation.spatial_probe import (
    SpatialProbe,
    SpatialProbeLatents,
    spatial_probe_split,
    train_spatial_probe,
)


def _with_square(n: int, seed: int, channels: int = 16, side: int = 16) -> tuple[torch.Tensor, ...]:
    """Random latents and their twins with a 3x3 square (+1 on 6 channels) at a random place.

    The square moves a channel's spatial mean by 9/256 of its amplitude and rarely its
    maximum, so mean-max features see it weakly; a 3x3 filter sees it plainly.
    """
    g = torch.Generator().manual_seed(seed)
    clean = torch.randn(n, channels, side, side, generator=g)
    over = clean.clone()
    for i in range(n):
        y, x = (int(v) for v in torch.randint(0, side - 2, (2,), generator=g))
        over[i, :6, y : y + 3, x : x + 3] += 1.0
    return clean, over


def test_spatial_probe_finds_a_small_square_the_linear_probe_barely_sees() -> None:
    clean, over = _with_square(200, seed=0)
    res = train_spatial_probe(clean, over, seed=0)
    lin = train_linear_probe(probe_features(clean), probe_features(over), seed=0)
    assert res.accuracy >= 0.9 and res.ci_low > 0.5
    assert res.accuracy >= lin.accuracy + 0.1  # measured: 1.000 against 0.745
    assert res.n_test == lin.n_test == 200 and res.n_train == lin.n_train == 200  # same split
    assert res.features == "spatial" and 1 <= res.epochs <= 80
    assert res.ci_low <= res.accuracy <= res.ci_high


def test_spatial_probe_is_at_chance_on_identical_latents() -> None:
    clean = torch.randn(40, 8, 8, 8, generator=torch.Generator().manual_seed(2))
    res = train_spatial_probe(clean, clean.clone())
    assert res.accuracy == pytest.approx(0.5)  # each held-out pair: one right, one wrong
    assert res.ci_low < 0.5 < res.ci_high


def test_spatial_probe_is_near_chance_when_both_arms_come_from_one_distribution() -> None:
    g = torch.Generator().manual_seed(3)
    clean, over = torch.randn(80, 8, 8, 8, generator=g), torch.randn(80, 8, 8, 8, generator=g)
    res = train_spatial_probe(clean, over)
    assert 0.3 <= res.accuracy <= 0.7  # seeds 0-7: 0.36-0.53 (80 held-out latents)


def _background_trap(seed: int, n: int = 120, k: int = 8) -> tuple[torch.Tensor, torch.Tensor]:
    """``k`` backgrounds, each the clean latent of ``n / k`` pairs; overlays are fresh noise.

    Nothing tells a clean latent from an overlaid one except having seen that very background:
    a probe whose split puts pairs of one background on both sides memorises the backgrounds.
    """
    g = torch.Generator().manual_seed(seed)
    backgrounds = torch.randn(k, 16, 8, 8, generator=g)
    return backgrounds[torch.arange(n) % k], torch.randn(n, 16, 8, 8, generator=g)


def test_pairs_of_one_background_stay_on_one_side() -> None:
    clean, _ = _background_trap(0)
    group = torch.arange(120) % 8
    for seed in range(4):
        test, fit, val = spatial_probe_split(clean, seed=seed)
        assert len(test) + len(fit) + len(val) == 120 and min(len(test), len(fit), len(val)) > 0
        sides = [set(group[idx].tolist()) for idx in (test, fit, val)]
        assert not sides[0] & sides[1] and not sides[0] & sides[2] and not sides[1] & sides[2]
        # the held-out pairs are exactly the linear probe's
        lin_test, lin_train = _grouped_split(probe_features(clean), 0.5, seed)
        assert torch.equal(test, lin_test)
        assert sorted(torch.cat([fit, val]).tolist()) == sorted(lin_train.tolist())


def test_the_grouped_split_defeats_memorised_backgrounds() -> None:
    clean, over = _background_trap(0)
    res = train_spatial_probe(clean, over, seed=0)
    # seeds 0-7: 0.38-0.50 (the held-out clean latents are 4 backgrounds, so the accuracy
    # swings more than its Wilson interval says); 0.93-0.98 with a split that ignores groups
    assert res.accuracy <= 0.6


def test_spatial_probe_uses_the_linear_probes_splitter(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []

    def spy(keys: torch.Tensor, fraction: float, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
        calls.append(keys.shape[0])
        return probe_module._grouped_split(keys, fraction, seed)

    monkeypatch.setattr(spatial_module, "_grouped_split", spy)
    clean, over = _background_trap(1, n=40, k=5)
    train_spatial_probe(clean, over, epochs=2)
    assert calls[0] == 40 and len(calls) == 2  # the held-out split, then the inner one


def test_spatial_probe_is_deterministic_and_leaves_the_global_rng_alone() -> None:
    clean, over = _with_square(60, seed=1, channels=8, side=10)
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    a = train_spatial_probe(clean, over, seed=4, epochs=5)
    assert torch.equal(torch.random.get_rng_state(), before)
    b = train_spatial_probe(clean, over, seed=4, epochs=5)
    assert a == b


def test_spatial_probe_needs_pairs_of_spatial_latents() -> None:
    with pytest.raises(ValueError, match="at least 4 pairs"):
        train_spatial_probe(torch.randn(3, 2, 4, 4), torch.randn(3, 2, 4, 4))
    with pytest.raises(ValueError, match=r"\(N, C, h, w\)"):
        train_spatial_probe(torch.randn(5, 4), torch.randn(5, 4))
    with pytest.raises(ValueError, match=r"\(N, C, h, w\)"):
        train_spatial_probe(torch.randn(5, 2, 4, 4), torch.randn(5, 2, 4, 3))


def test_spatial_probe_module_reads_any_grid() -> None:
    net = SpatialProbe(in_channels=6, hidden=8)
    for h, w in ((4, 4), (5, 9)):
        z = torch.randn(3, 6, h, w)
        assert net.logit_map(z).shape == (3, 1, h, w) and net(z).shape == (3,)


def test_latents_metric_gathers_batches_in_order() -> None:
    m = SpatialProbeLatents()
    with pytest.warns(UserWarning, match="before the ``update``"):
        assert m.compute()[0].shape[0] == 0
    clean, over = _with_square(12, seed=2, channels=4, side=6)
    for i in range(0, 12, 5):
        m.update(clean[i : i + 5], over[i : i + 5])
    got_c, got_o = m.compute()
    assert torch.equal(got_c, clean) and torch.equal(got_o, over)
    assert m.fit(seed=0, epochs=2) == train_spatial_probe(clean, over, seed=0, epochs=2)
