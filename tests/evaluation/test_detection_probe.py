"""``tools/detection_probe.py``: the mask-given encoder reads each arm's mask; the head's loss."""

import importlib.util
import sys
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch
import torch.nn.functional as F

from blindkit.data import SyntheticShapesDataModule
from blindkit.models import VQVAE2

_TOOL = Path(__file__).resolve().parents[2] / "tools" / "detection_probe.py"


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("detection_probe", _TOOL)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["detection_probe"] = mod
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop("detection_probe", None)


def _batch():
    pl.seed_everything(0)
    dm = SyntheticShapesDataModule(size=32, train_length=16, val_length=8, batch_size=4)
    dm.setup("fit")
    dm.trainer = None
    return dm.on_after_batch_transfer(next(iter(dm.train_dataloader())), 0)


def test_the_mask_given_encoder_reads_each_arms_mask(tool, tiny_net_kwargs):
    batch = _batch()
    assert batch["overlay_mask"].sum() > 0
    task = tool.MaskGivenBlindTask(net=tool.MaskInputVQVAE2(**tiny_net_kwargs))
    seen = []
    task.net.enc_b.register_forward_pre_hook(lambda mod, args: seen.append(args[0].detach()))
    task.compute_losses(batch, update=False)
    (x,) = seen
    b = batch["image"].shape[0]
    assert x.shape[1] == 4
    assert torch.equal(x[:b, :3], batch["image"]) and torch.equal(
        x[b : 2 * b, :3], batch["overlay"]
    )
    assert torch.all(x[:b, 3] == 0)  # the clean arm: no mask
    assert torch.equal(x[b : 2 * b, 3:], batch["overlay_mask"])  # the overlaid arm: M
    if "natural" in batch:
        assert torch.equal(x[2 * b :, 3:], batch["natural_mask"])
    assert task.net.channel is None  # not left set for the next call
    recon, _ = task.net(batch["image"], update=False)
    assert recon.shape == batch["image"].shape  # it draws RGB


def test_the_mask_matters_to_the_encoding(tool, tiny_net_kwargs):
    torch.manual_seed(0)
    net = tool.MaskInputVQVAE2(**tiny_net_kwargs).eval()
    x = torch.rand(2, 3, 32, 32)
    plain = net.encode(x, update=False).pre_bottom
    net.channel = torch.ones(2, 1, 32, 32)
    masked = net.encode(x, update=False).pre_bottom
    assert not torch.allclose(plain, masked)


def test_mask_given_refuses_a_plain_network(tool, tiny_net_kwargs):
    task = tool.MaskGivenBlindTask(net=VQVAE2(**tiny_net_kwargs))
    with pytest.raises(TypeError, match="MaskInputVQVAE2"):
        task.compute_losses(_batch(), update=False)


def test_the_mask_head_adds_its_cross_entropy_and_learns(tool, tiny_net_kwargs):
    batch = _batch()
    torch.manual_seed(0)
    task = tool.MaskHeadBlindTask(net=VQVAE2(**tiny_net_kwargs), mask_weight=2.0).eval()
    with torch.no_grad():
        terms, _, _ = task.compute_losses(batch, update=False)
        task.mask_weight = 0.0
        plain, _, _ = task.compute_losses(batch, update=False)
        nat = [batch["natural"]] if "natural" in batch else []
        h = task.net.enc_b(torch.cat([batch["image"], batch["overlay"], *nat]))
    masks = [torch.zeros_like(batch["overlay_mask"]), batch["overlay_mask"]]
    if "natural" in batch:
        masks.append(batch["natural_mask"])
    target = F.adaptive_avg_pool2d(torch.cat(masks), h.shape[-2:])
    with torch.no_grad():
        bce = F.binary_cross_entropy_with_logits(task.mask_head(h), target)
    assert float(terms.total - plain.total) == pytest.approx(2.0 * float(bce), rel=1e-4)
    task.mask_weight = 2.0
    terms, _, _ = task.compute_losses(batch, update=False)
    terms.total.backward()
    assert task.mask_head[0].weight.grad.abs().sum() > 0
    assert task.net.enc_b.net[0].weight.grad.abs().sum() > 0


def test_detection_figures_by_hand(tool):
    target = torch.tensor([1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    perfect = tool.detection_figures(target * 0.98 + 0.01, target)
    assert perfect["iou"] == 1.0 and perfect["auc"] == 1.0
    assert perfect["bce"] < 0.05 < perfect["bce_constant"]
    flat = tool.detection_figures(torch.full_like(target, 0.25), target)
    assert flat["auc"] == 0.5 and flat["iou"] == 0.0
    assert flat["bce"] == pytest.approx(flat["bce_constant"], rel=1e-4)
    inverted = tool.detection_figures(1 - target, target)
    assert inverted["auc"] == 0.0
