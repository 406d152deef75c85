"""Mask encodings and hostile image files (issue 13): 0/1 masks, decoder limits."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from blindkit.data.errors import BadImageError, MaskError
from blindkit.data.io import read_image
from blindkit.data.masks import read_mask


@pytest.mark.parametrize("on", [1, 255])
def test_a_0_1_mask_reads_like_a_0_255_one(tmp_path: Path, on: int) -> None:
    m = np.zeros((8, 8), np.uint8)
    m[2:5, 3:6] = on
    path = tmp_path / f"m{on}.png"
    cv2.imwrite(str(path), m)
    got = read_mask(path)
    assert got.shape == (1, 8, 8) and int(got.sum()) == 9 and got[0, 3, 4] == 1.0


def test_a_faint_mask_never_vanishes(tmp_path: Path) -> None:
    m = np.zeros((8, 8), np.uint8)
    m[0, 0], m[1, 1] = 2, 90  # all below half scale: two instance ids, not an empty mask
    cv2.imwrite(str(tmp_path / "faint.png"), m)
    assert read_mask(tmp_path / "faint.png").sum() == 2
    with pytest.raises(MaskError, match=r"faint\.png: soft mask .* none above the threshold"):
        read_mask(tmp_path / "faint.png", encoding="soft")


def _png_claiming(width: int, height: int) -> bytes:
    """A tiny PNG whose header claims ``width x height`` (the data is a few bytes)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b"\0"))
        + chunk(b"IEND", b"")
    )


def test_a_png_claiming_60000_squared_pixels_is_one_error(tmp_path: Path) -> None:
    path = tmp_path / "huge.png"
    path.write_bytes(_png_claiming(60000, 60000))
    assert path.stat().st_size < 100
    with pytest.raises(BadImageError, match="header claims more pixels") as info:
        read_image(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(MaskError, match=r"huge\.png"):
        read_mask(path)
