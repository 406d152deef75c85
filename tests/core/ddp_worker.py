"""Run a few training steps, on 1 process or on 2 CPU processes under DDP (gloo).

Usage: python ddp_worker.py OUT_DIR {ddp,single} {blind,vqvae} {kmeans,random}

Each rank saves its final state dict to OUT_DIR/rank<R>.pt. Lightning's ``ddp`` strategy
re-launches this script for rank 1, which is why it is a script and not a test function.
"""

import functools
import sys
from pathlib import Path

import lightning.pytorch as pl
import torch

from blindkit.data import SyntheticShapesDataModule
from blindkit.models import VQVAE2
from blindkit.tasks import BlindTask, VQVAETask

GLOBAL_BATCH = 8


def main() -> None:
    out, mode, task_name, init = Path(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4]
    torch.set_num_threads(1)
    pl.seed_everything(0, workers=True)
    devices = 2 if mode == "ddp" else 1
    net = VQVAE2(
        channels=16, res_blocks=1, res_channels=8, embed_dim=8, num_codes=16,
        codebook_init=init, dead_code_threshold=1.0 if init == "kmeans" else 0.0,
    )
    # SGD for the comparison: Adam's first steps are ~lr * sign(g), so float noise on
    # near-zero gradients would flip whole steps and hide real differences.
    task = (BlindTask if task_name == "blind" else VQVAETask)(
        net, grid_size=0, optimizer=functools.partial(torch.optim.SGD, lr=0.02)
    )
    dm = SyntheticShapesDataModule(
        size=32, train_length=64, val_length=8, batch_size=GLOBAL_BATCH // devices, shuffle=False
    )
    trainer = pl.Trainer(
        max_steps=5, accelerator="cpu", devices=devices,
        strategy="ddp" if mode == "ddp" else "auto", logger=False, enable_checkpointing=False,
        enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0,
    )
    trainer.fit(task, dm)
    out.mkdir(parents=True, exist_ok=True)
    torch.save(task.net.state_dict(), out / f"rank{trainer.global_rank}.pt")


if __name__ == "__main__":
    main()
