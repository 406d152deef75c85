"""``tools/decoder_probe.py``: only the decoder learns; the encoder and codebooks stay put."""

import importlib.util
from pathlib import Path

import lightning.pytorch as pl
import torch

from blindkit.data import SyntheticShapesDataModule
from blindkit.models import VQVAE2
from blindkit.tasks import BlindTask

_TOOL = Path(__file__).resolve().parents[2] / "tools" / "decoder_probe.py"


def _tool():
    spec = importlib.util.spec_from_file_location("decoder_probe", _TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_only_the_decoder_learns(tiny_net_kwargs):
    tool = _tool()
    pl.seed_everything(0)
    net = VQVAE2(**tiny_net_kwargs)
    dm = SyntheticShapesDataModule(size=32, train_length=32, val_length=8, batch_size=8)
    dm.setup("fit")
    dm.trainer = None
    batch = dm.on_after_batch_transfer(next(iter(dm.train_dataloader())), 0)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    judge = BlindTask(net=net, omega=0.0, omega_warmup=0.0, omega_ramp=0.0).eval()
    with torch.no_grad():
        start = float(judge.compute_losses(batch, update=False)[0].recon)
    tool.probe_decoder(net, dm, steps=40, enable_progress_bar=False)
    after = net.state_dict()
    for k, v in before.items():
        if k.startswith(("upsample_t.", "dec.")):  # the decoder proper, nothing else
            continue
        assert torch.equal(v, after[k]), f"{k} moved"
    assert any(not torch.equal(before[k], after[k]) for k in after if k.startswith("dec."))
    judge.eval()
    with torch.no_grad():
        end = float(judge.compute_losses(batch, update=False)[0].recon)
    assert end < 0.8 * start, (start, end)
