import lightning.pytorch as pl
import pytest
import torch

from blindkit.data import SyntheticShapesDataModule
from blindkit.models import VQVAE2
from blindkit.tasks import BlindTask, NonFiniteLossError, VQVAETask


class _Losses(pl.Callback):
    def __init__(self):
        self.values = []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        self.values.append(float(outputs["loss"]))


@pytest.mark.parametrize("precision", ["32-true", "bf16-mixed"])
@pytest.mark.parametrize("task_cls", [BlindTask, VQVAETask])
def test_trains_without_nans(precision, task_cls, tiny_net_kwargs):
    pl.seed_everything(0)
    rec = _Losses()
    trainer = pl.Trainer(
        max_steps=12, accelerator="cpu", precision=precision, logger=False,
        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
        limit_val_batches=1, callbacks=[rec],
    )
    task = task_cls(VQVAE2(**tiny_net_kwargs), grid_size=0)
    trainer.fit(task, SyntheticShapesDataModule(size=32, train_length=96, batch_size=8))
    assert len(rec.values) == 12 and all(torch.isfinite(torch.tensor(rec.values)))
    assert task.net.quantize_b.embedding.dtype == torch.float32
    assert min(rec.values[-3:]) < rec.values[0]  # it is learning, not just finite


class _NaNData(SyntheticShapesDataModule):
    def on_after_batch_transfer(self, batch, dataloader_idx):
        batch = super().on_after_batch_transfer(batch, dataloader_idx)
        if self.trainer.global_step == 3:
            batch["overlay"] = batch["overlay"] * float("nan")
        return batch


def test_non_finite_loss_stops_the_run_naming_step_and_term(tiny_net_kwargs):
    trainer = pl.Trainer(
        max_steps=6, accelerator="cpu", logger=False, enable_checkpointing=False,
        enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0,
    )
    task = BlindTask(VQVAE2(**tiny_net_kwargs), grid_size=0)
    with pytest.raises(NonFiniteLossError, match=r"at step 3 .*term 'loss_vq'"):
        trainer.fit(task, _NaNData(size=32, train_length=64, batch_size=8))
