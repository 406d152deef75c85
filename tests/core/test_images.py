"""``blindkit.images``: the one home of PNG writing and image grids."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from blindkit.data.io import read_image
from blindkit.images import make_grid, to_uint8, write_png, write_uint8


def test_write_png_round_trips_to_8_bit_and_makes_the_folder(tmp_path: Path) -> None:
    x = torch.rand(3, 5, 7, generator=torch.Generator().manual_seed(0))
    path = write_png(tmp_path / "sub" / "a.png", x)
    assert (read_image(path) - x).abs().max().item() <= 0.5 / 255 + 1e-6


def test_to_uint8_is_opencv_order_and_rounds() -> None:
    x = torch.zeros(3, 1, 1)
    x[0] = 1.0  # red
    x[2] = 0.5 / 255 + 1e-4  # rounds up to 1
    assert to_uint8(x)[0, 0].tolist() == [1, 0, 255]


def test_write_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"bad\.png.*\(2, 4, 4\)"):
        write_png(tmp_path / "bad.png", torch.zeros(2, 4, 4))
    with pytest.raises(OSError, match=r"x\.nosuchformat"):
        write_uint8(tmp_path / "x.nosuchformat", np.zeros((4, 4, 3), np.uint8))


def test_make_grid_tiles_row_major_with_white_padding() -> None:
    images = torch.stack([torch.full((1, 2, 2), v) for v in (0.1, 0.2, 0.3)])
    grid = make_grid(images, nrow=2, pad=1)
    assert grid.shape == (3, 2 * 3 + 1, 2 * 3 + 1)
    assert grid[0, 1, 1].item() == pytest.approx(0.1)  # grey: one channel shown on all three
    assert grid[2, 1, 4].item() == pytest.approx(0.2)
    assert grid[1, 4, 1].item() == pytest.approx(0.3)
    assert grid[:, 4:6, 4:6].eq(1).all() and grid[:, 0].eq(1).all()
