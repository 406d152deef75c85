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


def test_the_mask_mode_is_decided_once_by_the_data(tiny_net_kwargs):
    """BlindDataModule(mask_mode) alone chooses binary or soft M; the task uses M as it comes."""
    import inspect

    from blindkit.data import BlindDataModule, SyntheticShapesDataModule

    assert "mask_mode" not in inspect.signature(BlindTask).parameters
    assert "mask_mode" in inspect.signature(BlindDataModule).parameters

    def pairs(mode):
        dm = SyntheticShapesDataModule(size=32, train_length=1, val_length=4, batch_size=4,
                                       mask_mode=mode)
        dm.setup("validate")
        return dm.compose(next(iter(dm.val_dataloader())), train=False)[0]

    binary, soft = pairs("binary"), pairs("soft")
    assert torch.equal(binary["overlay"], soft["overlay"])  # the same pairs, two masks
    assert set(binary["overlay_mask"].unique().tolist()) == {0.0, 1.0}
    fractional = (soft["overlay_mask"] > 0) & (soft["overlay_mask"] < 1)
    assert fractional.any()
    torch.manual_seed(0)
    task = BlindTask(VQVAE2(**tiny_net_kwargs)).eval()
    with torch.no_grad():
        l_b = task.compute_losses(binary, update=False)[0]
        l_s = task.compute_losses(soft, update=False)[0]
        thresholded = dict(soft, overlay_mask=(soft["overlay_mask"] > 0.5).float())
        l_t = task.compute_losses(thresholded, update=False)[0]
    # the soft weights reach L_o as they are: not re-thresholded, not made binary
    assert l_s.overlay_recon != l_b.overlay_recon and l_s.overlay_recon != l_t.overlay_recon


def test_a_recipe_cannot_choose_the_mask_mode_on_the_task(tmp_path, capsys):
    from blindkit.cli import main

    code = main(["fit", "--config", "tiny_blind", "--model.init_args.mask_mode", "binary",
                 "--trainer.default_root_dir", str(tmp_path)])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2 and len(err) == 1 and "mask_mode" in err[0], err
