"""A run stopped mid-way and resumed from its checkpoint continues the same trajectory."""

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import ModelCheckpoint

from blindkit.data import SyntheticShapesDataModule
from blindkit.models import VQVAE2
from blindkit.tasks import BlindTask


class _StopAt(pl.Callback):
    """Stop the run at a step, as an interrupted job does (the schedule keeps max_steps)."""

    def __init__(self, step):
        self.step = step

    def on_train_batch_end(self, trainer, *args):
        if trainer.global_step >= self.step:
            trainer.should_stop = True


def _fit(tmp, max_steps, tiny, ckpt_path=None, stop_at=None):
    pl.seed_everything(0, workers=True)
    task = BlindTask(VQVAE2(**tiny), grid_size=0)
    dm = SyntheticShapesDataModule(size=32, train_length=24, val_length=8, batch_size=8)
    trainer = pl.Trainer(
        max_steps=max_steps,
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        deterministic=True,
        default_root_dir=tmp,
        callbacks=[ModelCheckpoint(dirpath=tmp, save_last=True)]
        + ([_StopAt(stop_at)] if stop_at else []),
    )
    trainer.fit(task, dm, ckpt_path=ckpt_path)
    return task


def test_resume_continues_the_same_trajectory(tmp_path, tiny_net_kwargs):
    full = _fit(tmp_path / "full", 9, tiny_net_kwargs)
    # 3 steps per epoch: stop after two epochs, then resume to the same 9 steps.
    _fit(tmp_path / "part", 9, tiny_net_kwargs, stop_at=6)
    assert torch.load(tmp_path / "part" / "last.ckpt", weights_only=True)["global_step"] == 6
    resumed = _fit(tmp_path / "part", 9, tiny_net_kwargs, ckpt_path=tmp_path / "part" / "last.ckpt")
    a, b = full.state_dict(), resumed.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.allclose(a[k].float(), b[k].float(), atol=1e-6), k
    # ...and the run really moved after the resume point.
    part = torch.load(tmp_path / "part" / "last.ckpt", weights_only=True)
    assert part["global_step"] == 9
