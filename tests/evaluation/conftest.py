"""Fixtures of the evaluation tests: tiny checkpoints and a tiny overlay set, built here."""

from __future__ import annotations

from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch

from blindkit.data import SyntheticShapesDataModule, shape_pairs
from blindkit.data.overlay_set import write_overlay_set
from blindkit.models import VQVAE2
from blindkit.tasks import BlindTask, VQVAETask

EVAL_NET = dict(channels=16, res_blocks=1, res_channels=8, embed_dim=8, num_codes=16)


def _train(task: pl.LightningModule, path: Path) -> Path:
    dm = SyntheticShapesDataModule(size=32, train_length=16, val_length=8, batch_size=8, seed=3)
    trainer = pl.Trainer(
        max_steps=2,
        accelerator="cpu",
        devices=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
    )
    trainer.fit(task, datamodule=dm)
    trainer.save_checkpoint(path)
    return path


@pytest.fixture
def eval_net_kwargs() -> dict[str, int]:
    """Constructor arguments of the tiny evaluation network."""
    return dict(EVAL_NET)


@pytest.fixture(scope="session")
def tiny_ckpts(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A blind and a non-blind checkpoint, each trained 2 steps on 32 px shapes."""
    root = tmp_path_factory.mktemp("ckpts")
    pl.seed_everything(0, verbose=False)
    blind = _train(BlindTask(net=VQVAE2(**EVAL_NET)), root / "blind.ckpt")
    pl.seed_everything(1, verbose=False)
    vqvae = _train(VQVAETask(net=VQVAE2(**EVAL_NET)), root / "vqvae.ckpt")
    return {"blind": blind, "vqvae": vqvae}


@pytest.fixture(scope="session")
def tiny_overlay_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """12 shape samples at 32 px in two classes; sample 0 ("disc") has an empty mask."""
    pairs = shape_pairs(12, 32, seed=7)
    samples = []
    for i in range(12):
        s = {k: v[i] for k, v in pairs.items()}
        mask = s["overlay_mask"]
        overlay = s["overlay"]
        if i == 0:
            mask, overlay = torch.zeros_like(mask), s["image"].clone()
        samples.append(
            {
                "image": s["image"],
                "overlay": overlay,
                "overlay_mask": mask,
                "class_name": "disc" if i % 2 == 0 else "box",
                "record": {"synthetic_index": i},
            }
        )
    root = tmp_path_factory.mktemp("overlay") / "set"
    return write_overlay_set(root, samples, {"source": "synthetic-shapes", "seed": 7})
