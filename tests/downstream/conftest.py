"""Fixtures of the downstream tests: tiny renders written by the simulator's writer."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from blindkit.sim.carpark.writer import CarparkData, write_run


@pytest.fixture(autouse=True)
def one_thread() -> Iterator[None]:
    """Train on one thread (faster on a shared 2-core machine); restore afterwards."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory) -> Path:
    """Two runs of a two-storey car park, centre camera, 32 px, a frame every 1.5 m."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("poses")
    data = CarparkData(size=32, floors=2, spacing=1.5)
    for run in ("D1T1", "D2T1"):
        write_run(out, data, run, ["centre"], progress=False)
    torch.set_num_threads(old)
    return out
