"""The pieces that keep the Siamese objective from collapsing: the code-agreement form of L_l,
the omega schedule, the gradient balance, the collapse monitor and the shift ratio."""

import math
import warnings

import pytest
import torch

from blindkit.data import shape_pairs
from blindkit.losses import code_agreement_loss, siamese_latent_loss
from blindkit.models import VQVAE2
from blindkit.tasks import BlindTask
from blindkit.tasks.collapse import CollapseMonitor, latent_shift_ratio


def _batch(n=4, size=32):
    return shape_pairs(n, size, seed=3)


def test_code_agreement_gradient_vanishes_on_the_clean_code_and_points_to_it():
    code = torch.randn(2, 4, 3, 3)
    on_code = code.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(code_agreement_loss(on_code, code), on_code)
    assert torch.all(g == 0)
    off = (code + 0.5).requires_grad_(True)
    (g,) = torch.autograd.grad(code_agreement_loss(off, code), off)
    # gradient descent moves every element back towards the clean code, proportionally
    assert torch.allclose(g, torch.full_like(g, 2 * 0.5 / g.numel()))
    # ...and the clean code is a target: no gradient reaches it
    target = code.clone().requires_grad_(True)
    loss = code_agreement_loss(off.detach() + 0.0, target)
    assert not loss.requires_grad


def test_paper_l1_gradient_does_not_shrink_near_the_target():
    """What the code-agreement form fixes: eq. (5)'s gradient has one size at any distance."""
    code = torch.zeros(1, 2, 2, 2)
    sizes = []
    for d in (1.0, 0.01):
        e = (code + d).requires_grad_(True)
        (g,) = torch.autograd.grad(siamese_latent_loss(e, code), e)
        sizes.append(float(g.abs().mean()))
    assert sizes[0] == pytest.approx(sizes[1])


def test_omega_schedule_warmup_then_linear_ramp(tiny_net_kwargs):
    task = BlindTask(VQVAE2(**tiny_net_kwargs), omega=0.5, omega_warmup=0.1, omega_ramp=0.04)
    assert [task.omega_at(s, 100) for s in (0, 9)] == [0.0, 0.0]
    assert [task.omega_at(s, 100) for s in (10, 11, 13, 99)] == [0.125, 0.25, 0.5, 0.5]
    flat = BlindTask(VQVAE2(**tiny_net_kwargs), omega=0.7, omega_warmup=0.0, omega_ramp=0.0)
    assert flat.omega_at(0) == 0.7
    with pytest.raises(RuntimeError, match="run's length"):
        task.omega_at(0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"latent_loss": "l2"}, "latent_loss"),
        ({"balance": "auto"}, "balance"),
        ({"omega_warmup": -0.1}, "omega_warmup"),
        ({"omega_warmup": 0.6, "omega_ramp": 0.6}, "omega_ramp"),
        ({"balance_every": 0}, "balance_every"),
    ],
)
def test_bad_objective_arguments_name_the_argument(kwargs, match, tiny_net_kwargs):
    with pytest.raises(ValueError, match=match):
        BlindTask(VQVAE2(**tiny_net_kwargs), **kwargs)


def test_gradnorm_balance_sets_the_siamese_gradient_to_omega_times_reconstruction(
    tiny_net_kwargs,
):
    torch.manual_seed(0)
    net = VQVAE2(**tiny_net_kwargs)
    task = BlindTask(net, omega=0.3, balance="gradnorm", latent_loss="code").train()
    terms, _, _ = task.compute_losses(_batch())
    w = net.quantize_conv_b.weight
    (g_vq,) = torch.autograd.grad(terms.vq, w, retain_graph=True)
    (g_s,) = torch.autograd.grad(terms.siamese, w, retain_graph=True)
    scale = float(task.siamese_scale)
    assert scale == pytest.approx(float(g_vq.norm() / g_s.norm()), rel=1e-4)
    # the total's Siamese part steers the shared layer with 0.3x the reconstruction's force
    (g_tot,) = torch.autograd.grad(terms.total, w)
    assert float((g_tot - g_vq).norm() / g_vq.norm()) == pytest.approx(0.3, rel=1e-3)


def test_total_is_eq8_of_its_terms(tiny_net_kwargs):
    torch.manual_seed(0)
    task = BlindTask(VQVAE2(**tiny_net_kwargs), omega=0.4, gamma_o=2.0).train()
    t, _, _ = task.compute_losses(_batch())
    expected = t.recon + t.quant + 0.4 * (t.latent + 2.0 * t.siamese_recon)
    assert t.overlay_recon is t.siamese_recon  # the deprecated name still reads
    assert float(t.total.detach()) == pytest.approx(float(expected.detach()), rel=1e-5)


def test_latent_shift_ratio_by_hand():
    clean = torch.tensor([[[[0.0]]], [[[2.0]]], [[[4.0]]]])  # (3, 1, 1, 1)
    over = clean + torch.tensor([1.0, -1.0, 0.0]).view(3, 1, 1, 1)
    # shift: (1 + 1 + 0) / 3; spread: |0-4|, |2-0|, |4-2| -> 8 / 3
    assert float(latent_shift_ratio(clean, over)) == pytest.approx((2 / 3) / (8 / 3))
    assert float(latent_shift_ratio(clean, clean)) == 0.0
    assert math.isnan(float(latent_shift_ratio(clean[:1], over[:1])))


def _feed(mon, recon, latent, step0=0):
    msgs = []
    for i, (r, lat) in enumerate(zip(recon, latent, strict=True)):
        m = mon.update(step0 + i, torch.tensor(r), torch.tensor(lat), True)
        if m:
            msgs.append(m)
    return msgs


def test_collapse_monitor_warns_once_when_recon_stalls_while_latent_grows():
    mon = CollapseMonitor(window=2, patience=2, growth=2.0)
    recon = [0.10, 0.10, 0.05, 0.05, 0.05, 0.05, 0.06, 0.06, 0.06, 0.06]
    latent = [0.01, 0.01, 0.01, 0.01, 0.02, 0.02, 0.05, 0.05, 0.08, 0.08]
    msgs = _feed(mon, recon, latent)
    assert len(msgs) == 1 and msgs[0].startswith("step 7:") and "L_l grew" in msgs[0]
    assert mon.end_over_min() == pytest.approx(8.0)
    state = mon.state_dict()
    again = CollapseMonitor()
    again.load_state_dict(state)
    assert again.warned_at == 7 and again.end_over_min() == pytest.approx(8.0)


def test_collapse_monitor_silent_while_reconstruction_improves():
    mon = CollapseMonitor(window=2, patience=2)
    recon = [0.1 * 0.8**i for i in range(12)]
    latent = [0.01 * 1.3**i for i in range(12)]  # L_l grows, but L_r keeps falling
    assert _feed(mon, recon, latent) == []
    # warm-up steps (omega 0) are not counted at all
    assert mon.update(99, torch.tensor(1.0), torch.tensor(1.0), active=False) is None


def test_training_step_warns_through_lightning(tiny_net_kwargs, monkeypatch):
    task = BlindTask(VQVAE2(**tiny_net_kwargs))
    task.monitor = CollapseMonitor(window=1, patience=1, growth=1.5)
    monkeypatch.setattr(task, "log", lambda *a, **k: None)
    monkeypatch.setattr(task, "log_dict", lambda *a, **k: None)
    seq = iter([(0.1, 0.01), (0.1, 0.01), (0.1, 0.05)])

    def fake(batch, update=None):
        r, lat = next(seq)
        terms, recon, enc = BlindTask.compute_losses(task, batch, update)
        return terms._replace(recon=torch.tensor(r), latent=torch.tensor(lat)), recon, enc

    monkeypatch.setattr(task, "compute_losses", fake)
    batch = _batch(2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for i in range(3):
            task.training_step(batch, i)
    assert any("collapsing the encoder" in str(w.message) for w in caught)
