"""Shared fixtures: tiny model sizes, seeded generators and the real-data tier."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
COCO128 = REPO.parent / "shared" / "data" / "coco128"

# One intra-op thread: the tests' tiny models gain little from a second, and on a shared
# 2-core machine two threads per process spin-wait on each other (measured 7x slower).
torch.set_num_threads(1)

TINY_NET = dict(channels=32, res_blocks=1, res_channels=8, embed_dim=16, num_codes=32)


@pytest.fixture
def tiny_net_kwargs() -> dict[str, int]:
    """Constructor arguments of a VQVAE2 small enough for CPU tests."""
    return dict(TINY_NET)


@pytest.fixture
def coco128_root() -> Path:
    """The real-data tier: ``../shared/data/coco128``, or a skip with the reason."""
    if not (COCO128 / "annotations" / "instances_train2017.json").is_file():
        pytest.skip(f"real-data tier: {COCO128} is absent (it lives beside the repository)")
    return COCO128


@pytest.fixture
def quiet_trainer() -> Callable[..., pl.Trainer]:
    """A factory of CPU Trainers without logger, checkpoints, progress bar or summary."""

    def make(**kw: Any) -> pl.Trainer:
        quiet = dict(
            accelerator="cpu",
            logger=False,
            enable_checkpointing=False,
            enable_progress_bar=False,
            enable_model_summary=False,
        )
        return pl.Trainer(**{**quiet, **kw})

    return make
