"""Fixtures of the simulator tests: a two-storey car park, renders on one CPU thread."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch

from blindkit.sim.carpark import CarparkLayout


@pytest.fixture(autouse=True)
def one_thread() -> Iterator[None]:
    """Render on one thread (faster on a shared 2-core machine); restore afterwards."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="session")
def layout() -> CarparkLayout:
    return CarparkLayout(floors=2)
