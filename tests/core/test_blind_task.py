import pytest
import torch

from blindkit.batch import validate_blind_batch
from blindkit.data import shape_pairs
from blindkit.models import VQVAE2
from blindkit.tasks import BlindTask, NonFiniteLossError


def _batch(n=4, size=32, natural=False):
    return shape_pairs(n, size, seed=3, natural=natural)


def test_one_batched_forward_pass(tiny_net_kwargs, monkeypatch):
    task = BlindTask(VQVAE2(**tiny_net_kwargs))
    calls = []
    orig = task.net.forward
    monkeypatch.setattr(task.net, "forward", lambda x, *a: calls.append(x.shape[0]) or orig(x, *a))
    task.compute_losses(_batch(4, natural=True))
    assert calls == [12]  # x_c, x_c' and natural in one pass


def test_gradient_of_l_r_vanishes_inside_mask(tiny_net_kwargs):
    """The overlaid arm's reconstruction term gives no reward for pixels of the class."""
    from blindkit.losses import masked_reconstruction_loss

    task = BlindTask(VQVAE2(**tiny_net_kwargs))
    batch = _batch(2)
    x_o = batch["overlay"].clone().requires_grad_(True)
    recon, _ = task.net(x_o)
    loss = masked_reconstruction_loss(x_o, recon, batch["overlay_mask"])
    (g,) = torch.autograd.grad(loss, recon)
    inside = batch["overlay_mask"].expand_as(g).bool()
    assert inside.any() and torch.all(g[inside] == 0)


@pytest.mark.parametrize("target", ["detach", "joint"])
def test_latent_target_stop_gradient(target, tiny_net_kwargs):
    net = VQVAE2(**tiny_net_kwargs)
    task = BlindTask(net, latent_loss="l1", latent_target=target, latent_space="pre")
    batch = _batch(2)
    enc = net.encode(torch.cat([batch["image"], batch["overlay"]]), update=False)
    loss = task._latent_pair(enc, 2)
    pre = enc.pre_bottom
    (g,) = torch.autograd.grad(loss, pre, retain_graph=True)
    clean_grad = g[:2].abs().sum()
    assert g[2:].abs().sum() > 0
    assert (clean_grad == 0) == (target == "detach")


def test_codebook_updated_only_from_clean_arm(tiny_net_kwargs):
    kw = dict(tiny_net_kwargs, codebook_init="random", dead_code_threshold=0.0)
    net, ref = VQVAE2(**kw).train(), VQVAE2(**kw).train()
    ref.load_state_dict(net.state_dict())
    batch = _batch(2)
    before = net.quantize_b.embedding.clone()
    BlindTask(net, codebook_update_from="clean").compute_losses(batch)
    ref.encode(batch["image"])  # the EMA sees x_c alone
    assert not torch.equal(before, net.quantize_b.embedding)
    for level in ("quantize_t", "quantize_b"):
        a, b = getattr(net, level), getattr(ref, level)
        assert torch.allclose(a.embedding, b.embedding, atol=1e-6)
        assert torch.allclose(a.cluster_size, b.cluster_size, atol=1e-6)
    assert BlindTask(net, codebook_update_from="all")._update_mask(2, 1, torch.device("cpu")).all()


def test_batch_contract_errors_name_the_key():
    b = _batch(2)
    del b["overlay_mask"]
    with pytest.raises(KeyError, match="overlay_mask"):
        validate_blind_batch(b)
    b = _batch(2)
    b["overlay_mask"] = b["overlay_mask"][:, :, :16]
    with pytest.raises(ValueError, match="overlay_mask"):
        validate_blind_batch(b)


def test_non_finite_loss_names_step_and_term(tiny_net_kwargs):
    task = BlindTask(VQVAE2(**tiny_net_kwargs))
    terms = {
        "loss": torch.tensor(float("nan")),
        "loss_r": torch.tensor(1.0),
        "loss_o": torch.tensor(float("inf")),
    }
    with pytest.raises(NonFiniteLossError, match=r"step 0 .*'loss_o'"):
        task.check_finite(terms)
