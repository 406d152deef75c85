"""Every ``blindkit fit`` leaves ``…/checkpoints/last.ckpt`` and says where it is; a run stopped
by ``max_time``, ``max_steps`` mid-epoch or Ctrl-C saves the step it stopped at (issue 13)."""

from __future__ import annotations

import time
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch

from blindkit.cli import main
from blindkit.data.synthetic import SyntheticShapesDataModule
from blindkit.models import VQVAE2
from blindkit.tasks import BlindTask
from blindkit.tasks.last_checkpoint import SaveLastOnStop, ensure_last_checkpoint

# 32 training images in batches of 8: 4 steps an epoch; 3 steps stop mid-epoch.
RUN = ["--config", "tiny_blind", "--trainer.limit_val_batches", "0"]


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


def test_fit_stopped_mid_epoch_leaves_last_ckpt_and_prints_it(tmp_path, capsys):
    root = tmp_path / "run"
    assert (
        main(["fit", *RUN, "--trainer.max_steps", "3", "--trainer.default_root_dir", str(root)])
        == 0
    )
    (last,) = root.rglob("last.ckpt")
    assert last.parent.name == "checkpoints"
    assert torch.load(last, weights_only=True)["global_step"] == 3
    err = capsys.readouterr().err
    assert f"blindkit: checkpoint: {last}" in err


def test_fit_on_epoch_boundaries_keeps_lightnings_checkpoint_and_a_last_copy(tmp_path):
    root = tmp_path / "run"
    assert (
        main(["fit", *RUN, "--trainer.max_steps", "4", "--trainer.default_root_dir", str(root)])
        == 0
    )
    names = sorted(p.name for p in root.rglob("*.ckpt"))
    assert names == ["epoch=0-step=4.ckpt", "last.ckpt"]


class _Interrupt(pl.Callback):
    def __init__(self, at: int) -> None:
        self.at = at

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if trainer.global_step == self.at:
            raise KeyboardInterrupt


class _Slow(pl.Callback):
    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        time.sleep(0.4)


def _trainer(root: Path, **kw) -> pl.Trainer:
    trainer = pl.Trainer(
        default_root_dir=root,
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        **kw,
    )
    ensure_last_checkpoint(trainer)
    return trainer


def _task() -> tuple[BlindTask, SyntheticShapesDataModule]:
    net = VQVAE2(channels=16, res_channels=8, res_blocks=1, embed_dim=8, num_codes=16)
    return BlindTask(net), SyntheticShapesDataModule(
        size=32, train_length=64, val_length=8, batch_size=8
    )


def test_ctrl_c_saves_the_step_it_stopped_at(tmp_path):
    torch.manual_seed(0)
    model, dm = _task()
    trainer = _trainer(tmp_path, max_epochs=3, callbacks=[_Interrupt(at=5)])
    with pytest.raises(SystemExit):  # Lightning exits 1 after a KeyboardInterrupt
        trainer.fit(model, dm)
    last = tmp_path / "checkpoints" / "last.ckpt"
    assert torch.load(last, weights_only=True)["global_step"] == 5


def test_max_time_saves_last_ckpt(tmp_path):
    torch.manual_seed(0)
    model, dm = _task()
    trainer = _trainer(tmp_path, max_time={"seconds": 1}, max_epochs=50, callbacks=[_Slow()])
    trainer.fit(model, dm)
    assert 1 <= trainer.global_step < 8  # stopped by the timer inside the first epoch
    ckpt = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == trainer.global_step
    assert any(isinstance(c, SaveLastOnStop) for c in trainer.callbacks)


def test_no_checkpoint_callback_no_file(tmp_path):
    model, dm = _task()
    trainer = _trainer(tmp_path, enable_checkpointing=False, max_steps=2)
    trainer.fit(model, dm)
    assert not list(tmp_path.rglob("*.ckpt"))
