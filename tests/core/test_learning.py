"""Blinding works: after a few hundred seeded CPU steps the blind model's D(e_c') looks like x_c
inside M (the class is not reconstructed), while the non-blind model's reconstructs the object."""

import functools

import lightning.pytorch as pl
import torch

from blindkit.data import SyntheticShapesDataModule
from blindkit.losses import masked_mse
from blindkit.models import VQVAE2
from blindkit.precision import resolve_precision
from blindkit.tasks import BlindTask, VQVAETask

STEPS = 600


def _train(task_cls, tiny_net_kwargs, **kw):
    pl.seed_everything(0, workers=True)
    dm = SyntheticShapesDataModule(size=32, train_length=STEPS * 16, val_length=32, batch_size=16)
    opt = functools.partial(torch.optim.Adam, lr=2e-3)
    task = task_cls(VQVAE2(**tiny_net_kwargs), grid_size=0, optimizer=opt, **kw)
    trainer = pl.Trainer(
        max_steps=STEPS,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        precision=resolve_precision("auto", "cpu"),  # bf16-mixed where the CPU has it
    )
    trainer.fit(task, dm)
    return task, dm


def _inside_error(task, dm):
    task.eval()
    batch, _ = dm.compose(next(iter(dm.val_dataloader())), train=False)
    with torch.no_grad():
        recon, _ = task.net(batch["overlay"], update=False)
    m = batch["overlay_mask"]
    return (
        masked_mse(batch["image"], recon, m).item(),
        masked_mse(batch["image"], recon, 1 - m).item(),
        masked_mse(batch["image"], batch["overlay"], m).item(),
    )


def test_blind_task_removes_the_class_by_a_margin(tiny_net_kwargs):
    blind, dm = _train(BlindTask, tiny_net_kwargs)
    plain, _ = _train(VQVAETask, tiny_net_kwargs)
    b_in, b_out, identity = _inside_error(blind, dm)
    p_in, p_out, _ = _inside_error(plain, dm)
    # Inside M the blind decoder's output is much closer to the clean image...
    # (seeded run on a 2-core CPU: blind 0.027, non-blind 0.094, identity 0.212)
    assert b_in < 0.65 * p_in, (b_in, p_in)
    assert b_in < 0.3 * identity, (b_in, identity)
    # ...while outside M both still reconstruct the scene far better than a blank guess...
    assert b_out < 0.5 * identity and p_out < 0.5 * identity, (b_out, p_out)
    # ...and the blind model is not blind by seeing nothing: outside M it stays within a
    # margin of the non-blind model (a collapsed encoder decodes every image to one blur).
    # (seeded: blind 0.020, non-blind 0.020; the paper's exact form, which collapses: 0.034)
    assert b_out < 1.25 * p_out, (b_out, p_out)
