import pytest
import torch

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
