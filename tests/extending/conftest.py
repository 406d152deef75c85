"""Fixtures of the extending tests (helpers and the plugin loading: extending_helpers.py)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from extending_helpers import CARPARK_RUNS, TINY_NET


# ------------------------------------------------------------------ session data
@pytest.fixture(scope="session")
def carpark_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three car-park runs (``D1T1``, ``D1T2``, ``D2T1``), centre camera, 32 px, one floor."""
    from blindkit.sim.carpark.writer import CarparkData, write_run

    root = tmp_path_factory.mktemp("carpark")
    data = CarparkData(size=32, floors=1, spacing=4.0, batch=16)
    for run in CARPARK_RUNS:
        write_run(root, data, run, ("centre",), progress=False)
    return root


@pytest.fixture(scope="session")
def encoder_ckpt(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny BlindTask checkpoint (one training step), for tasks on a frozen encoder."""
    import lightning.pytorch as pl

    from blindkit.data.synthetic import SyntheticShapesDataModule
    from blindkit.models import VQVAE2
    from blindkit.tasks import BlindTask

    out = tmp_path_factory.mktemp("encoder")
    pl.seed_everything(0, verbose=False)
    task = BlindTask(VQVAE2(**TINY_NET), grid_size=0)
    trainer = pl.Trainer(
        accelerator="cpu",
        max_steps=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        default_root_dir=out,
    )
    trainer.fit(
        task, SyntheticShapesDataModule(size=32, train_length=4, val_length=2, batch_size=2)
    )
    path = out / "tiny_blind.ckpt"
    trainer.save_checkpoint(path)
    return path


@pytest.fixture
def tiny_trainer() -> Callable[..., Any]:
    """A factory of CPU trainers that write nothing."""
    import lightning.pytorch as pl

    def make(**kw: Any) -> pl.Trainer:
        args: dict[str, Any] = dict(
            accelerator="cpu",
            devices=1,
            logger=False,
            enable_checkpointing=False,
            enable_progress_bar=False,
            enable_model_summary=False,
            num_sanity_val_steps=0,
        )
        args.update(kw)
        return pl.Trainer(**args)

    return make


@pytest.fixture(autouse=True)
def one_thread() -> Any:
    """One intra-op thread: these tests run tiny ops, where a second thread only waits (on a
    shared 2-core machine a 2-thread run of the recipe tests took 10x longer). Restored after."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
