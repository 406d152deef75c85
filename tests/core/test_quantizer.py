import pytest
import torch

import blindkit.models.quantizer as qmod
from blindkit.models import VectorQuantizerEMA


def _vq(**kw):
    kw.setdefault("init", "random")
    return VectorQuantizerEMA(**kw)


def test_ema_update_matches_hand_computation():
    torch.manual_seed(0)
    vq = _vq(num_codes=3, dim=2, decay=0.9, eps=1e-5, restart_dead=False)
    e0 = torch.tensor([[0.0, 0.0], [1.0, 1.0], [5.0, 5.0]])
    vq.embedding.copy_(e0)
    vq.embed_sum.copy_(e0)
    vq.cluster_size.fill_(1.0)
    # Four vectors: two near code 0, two near code 1, none near code 2.
    z = torch.tensor([[0.1, 0.0], [0.0, 0.2], [0.9, 1.1], [1.2, 0.8]])
    vq.train()
    out = vq(z.t().reshape(1, 2, 2, 2))
    assert out.indices.flatten().tolist() == [0, 0, 1, 1]
    counts = torch.tensor([2.0, 2.0, 0.0])
    sums = torch.stack([z[:2].sum(0), z[2:].sum(0), torch.zeros(2)])
    n_i = 0.9 * torch.ones(3) + 0.1 * counts
    m_i = 0.9 * e0 + 0.1 * sums
    n = n_i.sum()
    smoothed = (n_i + 1e-5) / (n + 3 * 1e-5) * n
    expected = m_i / smoothed[:, None]
    assert torch.allclose(vq.cluster_size, n_i)
    assert torch.allclose(vq.embed_sum, m_i)
    assert torch.allclose(vq.embedding, expected, atol=1e-6)
    # The unused code keeps its place (non-zero initial cluster size), it does not explode.
    assert vq.embedding[2].norm() < 10


def test_straight_through_estimator_passes_gradients():
    vq = _vq(num_codes=8, dim=4)
    z = torch.randn(2, 4, 3, 3, requires_grad=True)
    out = vq(z, update=False)
    (out.quantized * torch.arange(4.0).view(1, 4, 1, 1)).sum().backward()
    expected = torch.arange(4.0).view(1, 4, 1, 1).expand_as(z)
    assert torch.allclose(z.grad, expected)


def test_commitment_gradient_pulls_encoder_to_code():
    vq = _vq(num_codes=4, dim=2, beta=0.25)
    z = torch.randn(1, 2, 4, 4, requires_grad=True)
    out = vq(z, update=False)
    out.commitment.backward()
    q = out.quantized.detach()
    assert torch.allclose(z.grad, 0.25 * 2 * (z.detach() - q) / z.numel(), atol=1e-6)


def test_skip_ema_switch_leaves_codebook_untouched():
    vq = _vq(num_codes=8, dim=4).train()
    before = {k: v.clone() for k, v in vq.state_dict().items()}
    vq(torch.randn(2, 4, 4, 4), update=False)
    for k, v in vq.state_dict().items():
        assert torch.equal(v, before[k]), k
    vq(torch.randn(2, 4, 4, 4))  # training mode updates by default
    assert not torch.equal(vq.embedding, before["embedding"])


def test_update_mask_excludes_samples_from_ema():
    vq = _vq(num_codes=8, dim=4, restart_dead=False).train()
    a, b = torch.randn(1, 4, 4, 4), torch.randn(1, 4, 4, 4) + 10
    ref = _vq(num_codes=8, dim=4, restart_dead=False).train()
    ref.load_state_dict(vq.state_dict())
    vq(torch.cat([a, b]), update_mask=torch.tensor([True, False]))
    ref(a)
    assert torch.allclose(vq.embedding, ref.embedding, atol=1e-6)
    assert torch.allclose(vq.cluster_size, ref.cluster_size)


def test_dead_codes_are_restarted_from_encoder_outputs():
    torch.manual_seed(0)
    vq = _vq(num_codes=16, dim=4, dead_code_threshold=0.6, decay=0.5).train()
    vq.embedding[8:] = 1000.0  # far away: never chosen, so their cluster size decays
    vq.embed_sum[8:] = 1000.0
    z = torch.randn(4, 4, 4, 4)
    out = vq(z)
    assert out.dead_codes == 0  # restarted in the same update
    assert vq.embedding.abs().max() < 100  # no code left at 1000
    flat = z.permute(0, 2, 3, 1).reshape(-1, 4)
    # Each restarted code is one of the encoder outputs of this batch.
    d = torch.cdist(vq.embedding[8:], flat).min(1).values
    assert d.max() < 1e-3
    no_restart = _vq(num_codes=16, dim=4, dead_code_threshold=0.6, decay=0.5, restart_dead=False)
    no_restart.embedding[8:] = 1000.0
    no_restart.embed_sum[8:] = 1000.0
    no_restart.train()(z)
    assert no_restart(z, update=False).dead_codes == 8


@pytest.mark.parametrize("init", ["kmeans", "sample"])
def test_data_dependent_init_on_first_batch(init):
    torch.manual_seed(0)
    vq = VectorQuantizerEMA(num_codes=4, dim=2, init=init, decay=0.999999).train()
    centres = torch.tensor([[5.0, 5.0], [-5.0, 5.0], [5.0, -5.0], [-5.0, -5.0]])
    pts = centres.repeat_interleave(25, 0) + 0.1 * torch.randn(100, 2)
    z = pts.t().reshape(1, 2, 10, 10)
    vq(z)
    assert bool(vq.initialized)
    near = torch.cdist(vq.embedding, centres).min(1).values
    assert near.max() < 1.5  # every code sits on the data
    if init == "kmeans":
        assert len(set(torch.cdist(vq.embedding, centres).argmin(1).tolist())) == 4


def test_runs_in_fp32_under_bf16_autocast():
    vq = _vq(num_codes=8, dim=4).train()
    z = torch.randn(2, 4, 4, 4).bfloat16()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = vq(z)
    assert vq.embedding.dtype == torch.float32
    assert out.quantized.dtype == torch.float32
    assert torch.isfinite(out.commitment)


def test_stats_perplexity_and_usage():
    vq = _vq(num_codes=4, dim=2)
    vq.embedding.copy_(torch.tensor([[0.0, 0], [10, 0], [0, 10], [10, 10]]))
    z = torch.tensor([[0.0, 0], [10, 0], [0, 10], [10, 10]]).t().reshape(1, 2, 2, 2)
    out = vq(z, update=False)
    assert out.perplexity.item() == pytest.approx(4.0, rel=1e-4)
    assert out.usage.item() == 1.0


_CENTRES = torch.tensor([[5.0, 5.0], [-5.0, 5.0], [5.0, -5.0], [-5.0, -5.0]])


@pytest.mark.parametrize("seed", range(8))
def test_kmeans_init_puts_a_code_on_each_separated_cluster(seed):
    # Draws with replacement and no k-means++ seeding left a cluster without a code at
    # seeds 0, 1 and 2 (a code 5.0 away from it).
    torch.manual_seed(seed)
    vq = VectorQuantizerEMA(num_codes=4, dim=2, init="kmeans", restart_dead=False).train()
    pts = _CENTRES.repeat_interleave(64, 0) + 0.01 * torch.randn(256, 2)
    vq(pts.t().reshape(1, 2, 16, 16))
    assert torch.cdist(_CENTRES, vq.embedding).min(1).values.max() < 0.05


def test_kmeans_pp_seeds_draw_without_replacement():
    # As many distinct rows as codes and no Lloyd step: every row becomes exactly one code.
    torch.manual_seed(0)
    x = torch.randn(32, 3)
    vq = VectorQuantizerEMA(
        num_codes=32, dim=3, init="kmeans", kmeans_iters=0, decay=1 - 1e-6, restart_dead=False
    ).train()
    vq(x.t().reshape(1, 3, 4, 8))
    gap = (vq.embedding[:, None] - x[None]).norm(dim=2)
    assert sorted(gap.argmin(1).tolist()) == list(range(32))
    assert gap.min(1).values.max() < 1e-4


@pytest.mark.parametrize(
    "rows",
    [
        torch.full((64, 4), 3.0),  # all identical
        torch.zeros(64, 4),  # all identical at the origin: no scale to take the noise from
        torch.randn(3, 4).repeat(20, 1),  # three distinct vectors
        torch.randn(5, 4),  # fewer vectors than codes
    ],
    ids=["identical", "zeros", "three-distinct", "five-rows"],
)
@pytest.mark.parametrize("init", ["kmeans", "sample"])
def test_init_with_fewer_distinct_vectors_than_codes_is_finite(rows, init):
    torch.manual_seed(0)
    vq = VectorQuantizerEMA(num_codes=16, dim=4, init=init).train()
    z = rows.t().reshape(1, 4, 1, -1)
    out = vq(z)
    assert bool(vq.initialized)
    for name, buf in vq.named_buffers():
        assert torch.isfinite(buf.float()).all(), name
    assert torch.isfinite(out.commitment) and torch.isfinite(out.perplexity)
    # Every code starts on (or within the noise of) a vector of the batch.
    assert torch.cdist(vq.embedding, rows).min(1).values.max() < 0.1
    for _ in range(3):  # the EMA updates and restarts that follow stay finite too
        vq(z)
    assert torch.isfinite(vq.embedding).all()


def test_kmeans_init_is_reproducible_from_the_global_seed():
    x = torch.randn(2, 8, 16, 16, generator=torch.Generator().manual_seed(5))

    def init(seed):
        torch.manual_seed(seed)
        vq = VectorQuantizerEMA(num_codes=64, dim=8, init="kmeans").train()
        vq(x)
        return vq.embedding.clone()

    assert torch.equal(init(3), init(3))
    assert not torch.equal(init(3), init(4))


def test_kmeans_init_subsamples_a_large_batch(monkeypatch):
    monkeypatch.setattr(qmod, "_KMEANS_MAX_ROWS", 100)
    torch.manual_seed(0)
    pts = _CENTRES.repeat_interleave(250, 0) + 0.01 * torch.randn(1000, 2)
    vq = VectorQuantizerEMA(num_codes=4, dim=2, init="kmeans", restart_dead=False).train()
    vq(pts.t().reshape(1, 2, 25, 40))
    assert torch.cdist(_CENTRES, vq.embedding).min(1).values.max() < 0.05


def test_quantizer_arithmetic_is_fp32_under_bf16_autocast():
    # Offset inputs: a bf16 ``addmm`` of the distances (||e||^2 - 2 z.e) loses the small
    # differences between codes, picks other codes and moves the EMA statistics.
    z = torch.randn(4, 16, 8, 8, generator=torch.Generator().manual_seed(0)) + 4.0
    torch.manual_seed(1)
    ref = VectorQuantizerEMA(num_codes=64, dim=16, init="kmeans").train()
    amp = VectorQuantizerEMA(num_codes=64, dim=16, init="kmeans").train()
    amp.load_state_dict(ref.state_dict())
    for step in range(4):  # the k-means init, then EMA updates and dead-code restarts
        zs = z + 0.05 * step
        torch.manual_seed(10 + step)
        out_ref = ref(zs)
        torch.manual_seed(10 + step)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out_amp = amp(zs)
        assert torch.equal(out_amp.indices, out_ref.indices), step
        assert torch.equal(out_amp.quantized, out_ref.quantized), step
        assert torch.equal(out_amp.commitment, out_ref.commitment), step
        for (name, a), b in zip(amp.named_buffers(), ref.buffers(), strict=True):
            assert a.dtype == b.dtype and torch.equal(a, b), (step, name)
    assert amp.embedding.dtype == amp.cluster_size.dtype == amp.embed_sum.dtype == torch.float32
    # The public search called directly under autocast (outside forward) is fp32 too.
    flat = z.permute(0, 2, 3, 1).reshape(-1, 16)
    expected = ref.nearest(flat)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert torch.equal(ref.nearest(flat), expected)
        assert torch.equal(ref.nearest(flat.bfloat16()), ref.nearest(flat.bfloat16().float()))
