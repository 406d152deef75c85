"""Decompression bombs: a header claiming too many pixels is refused before anything is decoded.

Each file here is a few dozen bytes whose header claims a huge image (PNG, JPEG, BMP, TIFF in
both byte orders, the three WebP kinds, GIF, Netpbm, Sun raster). ``cv2.imdecode`` is patched
to record calls: a refusal must come from the header alone, fast and without allocating the
image. The pixel limit (``MAX_IMAGE_PIXELS``, ``BLINDKIT_MAX_IMAGE_PIXELS``) moves both ways,
bad values of the variable are refused naming it, and cut-short headers are "not a readable
image", never an exception of another type.
"""

from __future__ import annotations

import struct
import tracemalloc
import zlib
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
from reliability_helpers import Untouched, one_line_error, run, smooth

from blindkit.data import io as data_io
from blindkit.data.errors import BadImageError, ImageLimitError, MaskError
from blindkit.data.image_header import image_format, read_header
from blindkit.data.io import read_image, read_rgba
from blindkit.data.masks import read_mask

VAR = "BLINDKIT_MAX_IMAGE_PIXELS"


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_bomb(w: int, h: int) -> bytes:
    """A valid PNG (correct CRCs) whose IHDR claims ``w`` x ``h`` RGB, with a tiny IDAT."""
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    idat = zlib.compress(b"\x00" * 4096, 9)
    return (
        b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", idat) + _chunk(b"IEND", b"")
    )


def jpeg_bomb(w: int, h: int, sof: int = 0xC0) -> bytes:
    """SOI, a JFIF APP0 segment, then a frame header (``SOFn``) claiming ``w`` x ``h``."""
    app0 = b"\xff\xe0" + struct.pack(">H", 16) + b"JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00"
    frame = struct.pack(">BHHB", 8, h, w, 3) + b"\x01\x22\x00\x02\x11\x01\x03\x11\x01"
    sofn = bytes([0xFF, sof]) + struct.pack(">H", 2 + len(frame)) + frame
    return b"\xff\xd8" + app0 + sofn + b"\xff\xd9"


def bmp_bomb(w: int, h: int) -> bytes:
    """A BITMAPINFOHEADER claiming ``w`` x ``h`` (top-down: negative height) at 24 bits."""
    info = struct.pack("<IiiHHIIiiII", 40, w, -h, 1, 24, 0, 0, 2835, 2835, 0, 0)
    return b"BM" + struct.pack("<IHHI", 54 + 16, 0, 0, 54) + info + b"\x00" * 16


def tiff_bomb(w: int, h: int, order: str = "<") -> bytes:
    """A TIFF whose first IFD claims ``w`` x ``h`` 8-bit grey in one strip (``<`` or ``>``)."""
    entries = [
        (256, 4, 1, w),
        (257, 4, 1, h),
        (258, 3, 1, 8),
        (259, 3, 1, 1),
        (262, 3, 1, 1),
        (273, 4, 1, 8 + 2 + 12 * 9 + 4),
        (277, 3, 1, 1),
        (278, 4, 1, h),
        (279, 4, 1, 16),
    ]
    ifd = struct.pack(order + "H", len(entries))
    for tag, kind, n, value in entries:
        packed = (
            struct.pack(order + "HH", value, 0) if kind == 3 else struct.pack(order + "I", value)
        )
        ifd += struct.pack(order + "HHI", tag, kind, n) + packed
    magic = b"II*\x00" if order == "<" else b"MM\x00*"
    return magic + struct.pack(order + "I", 8) + ifd + struct.pack(order + "I", 0) + b"\x00" * 16


def _riff(kind: bytes, body: bytes) -> bytes:
    chunk = kind + struct.pack("<I", len(body)) + body
    return b"RIFF" + struct.pack("<I", 4 + len(chunk)) + b"WEBP" + chunk


def webp_vp8_bomb(w: int, h: int) -> bytes:
    """Lossy WebP: a key frame's header (14-bit sides, so at most 16383 x 16383)."""
    return _riff(b"VP8 ", b"\x10\x02\x00\x9d\x01\x2a" + struct.pack("<HH", w, h) + b"\x00" * 8)


def webp_vp8l_bomb(w: int, h: int) -> bytes:
    """Lossless WebP: signature 0x2f and ``w-1``, ``h-1`` in 14 bits each."""
    bits = (w - 1) | (h - 1) << 14
    return _riff(b"VP8L", b"\x2f" + struct.pack("<I", bits) + b"\x00" * 8)


def webp_vp8x_bomb(w: int, h: int) -> bytes:
    """Extended WebP: a canvas of ``w`` x ``h`` (24 bits each, minus one)."""
    body = b"\x10\x00\x00\x00" + (w - 1).to_bytes(3, "little") + (h - 1).to_bytes(3, "little")
    return _riff(b"VP8X", body)


def gif_bomb(w: int, h: int) -> bytes:
    """A GIF logical screen of ``w`` x ``h``."""
    return b"GIF89a" + struct.pack("<HHBBB", w, h, 0x80, 0, 0) + b"\x00" * 6 + b";"


def pnm_bomb(w: int, h: int) -> bytes:
    """A binary PPM header (with a comment) claiming ``w`` x ``h``."""
    return f"P6\n# made by a test\n{w} {h}\n255\n".encode() + b"\x00" * 16


#: format -> (bomb builder, largest side it can claim).
BOMBS: dict[str, tuple[Callable[[int, int], bytes], int]] = {
    "png": (png_bomb, 20000),
    "jpeg-baseline": (jpeg_bomb, 20000),
    "jpeg-progressive": (lambda w, h: jpeg_bomb(w, h, 0xC2), 20000),
    "bmp": (bmp_bomb, 20000),
    "tiff-le": (tiff_bomb, 20000),
    "tiff-be": (lambda w, h: tiff_bomb(w, h, ">"), 20000),
    "webp-vp8": (webp_vp8_bomb, 16383),
    "webp-vp8l": (webp_vp8l_bomb, 16384),
    "webp-vp8x": (webp_vp8x_bomb, 20000),
    "gif": (gif_bomb, 20000),
    "pnm": (pnm_bomb, 20000),
}


@pytest.fixture
def no_decode(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Record every ``cv2.imdecode`` call (each returns ``None``): a refusal needs none."""
    calls: list[int] = []

    def imdecode(buf: np.ndarray, flags: int) -> None:
        calls.append(len(buf))
        return None

    monkeypatch.setattr(cv2, "imdecode", imdecode)
    return calls


@pytest.mark.parametrize("fmt", list(BOMBS))
def test_header_bomb_is_refused_before_decoding(
    fmt: str, tmp_path: Path, no_decode: list[int]
) -> None:
    build, side = BOMBS[fmt]
    path = tmp_path / f"bomb.{fmt}"
    path.write_bytes(build(side, side))
    keep = Untouched(path)
    tracemalloc.start()
    with pytest.raises(BadImageError) as info:
        read_image(path)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    msg = str(info.value)
    assert msg.startswith(f"{path}: header claims more pixels") and "\n" not in msg, msg
    assert f"{side}x{side} px ({side * side:,})" in msg and VAR in msg, msg
    assert "89,478,485" in msg and "MAX_IMAGE_PIXELS" in msg
    assert no_decode == [] and peak < 8 * 2**20, (no_decode, peak)  # never decoded, no buffer
    keep.check()


@pytest.mark.parametrize("fmt", ["png", "tiff-be", "webp-vp8x"])
def test_header_bomb_as_a_mask_or_cutout_is_refused_by_name(
    fmt: str, tmp_path: Path, no_decode: list[int]
) -> None:
    build, side = BOMBS[fmt]
    path = tmp_path / "00001_car.png"
    path.write_bytes(build(side, side))
    with pytest.raises(MaskError, match=r"00001_car\.png: header claims more pixels"):
        read_mask(path)
    with pytest.raises(BadImageError, match=r"00001_car\.png: header claims more pixels"):
        read_rgba(path)
    assert no_decode == []


def _encoded(ext: str, arr: np.ndarray, params: tuple[int, ...] = ()) -> bytes:
    ok, buf = cv2.imencode(ext, arr, list(params))
    assert ok
    return buf.tobytes()


def _stray(jpeg: bytes) -> bytes:
    """Two stray bytes after the JFIF segment (libjpeg reads on, with a warning)."""
    assert jpeg[2:4] == b"\xff\xe0" and jpeg[20] == 0xFF
    return jpeg[:20] + b"\x00\x00" + jpeg[20:]


_IMG = smooth(7, 13)
#: Real files of every format read here: the header reader must agree with OpenCV.
REAL: dict[str, Callable[[], bytes]] = {
    "png": lambda: _encoded(".png", _IMG),
    "png-rgba-16": lambda: _encoded(".png", np.dstack([_IMG, _IMG[:, :, :1]]).astype(np.uint16)),
    "jpeg": lambda: _encoded(".jpg", _IMG),
    "jpeg-progressive": lambda: _encoded(".jpg", _IMG, (cv2.IMWRITE_JPEG_PROGRESSIVE, 1)),
    "jpeg-stray-bytes": lambda: _stray(_encoded(".jpg", _IMG)),
    "bmp": lambda: _encoded(".bmp", _IMG),
    "tiff": lambda: _encoded(".tiff", _IMG),
    "tiff-float": lambda: _encoded(".tiff", _IMG.astype(np.float32) / 255),
    "webp-lossy": lambda: _encoded(".webp", _IMG),
    "webp-lossless": lambda: _encoded(".webp", _IMG, (cv2.IMWRITE_WEBP_QUALITY, 101)),
    "webp-alpha": lambda: _encoded(".webp", np.dstack([_IMG, _IMG[:, :, :1]])),
    "gif": lambda: _encoded(".gif", _IMG),
    "ppm": lambda: _encoded(".ppm", _IMG),
    "sun-raster": lambda: _encoded(".ras", _IMG),
}


@pytest.mark.parametrize("name", list(REAL))
def test_header_reader_agrees_with_opencv_on_real_files(name: str, tmp_path: Path) -> None:
    data = REAL[name]()
    header = read_header(data)
    assert header is not None and (header.height, header.width) == (7, 13), header
    assert image_format(data) == header.format
    path = tmp_path / f"{name}.img"
    path.write_bytes(data)
    assert tuple(read_image(path).shape) == (3, 7, 13)


def _limit_case(tmp_path: Path, side: int) -> Path:
    path = tmp_path / f"{side}.png"
    path.write_bytes(_encoded(".png", smooth(side, side)))
    return path


@pytest.mark.parametrize("how", ["variable", "attribute"])
def test_a_lowered_limit_refuses_11x11_and_reads_10x10(
    how: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    if how == "variable":
        monkeypatch.setenv(VAR, "100")
    else:
        monkeypatch.delenv(VAR, raising=False)
        monkeypatch.setattr(data_io, "MAX_IMAGE_PIXELS", 100)
    with pytest.raises(BadImageError, match=r"11x11 px \(121\) is over the limit of 100 pixels"):
        read_image(_limit_case(tmp_path, 11))
    assert tuple(read_image(_limit_case(tmp_path, 10)).shape) == (3, 10, 10)


def test_the_variable_overrides_the_attribute(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(data_io, "MAX_IMAGE_PIXELS", 100)
    monkeypatch.setenv(VAR, "121")
    assert tuple(read_image(_limit_case(tmp_path, 11)).shape) == (3, 11, 11)


def test_a_raised_limit_lets_a_large_header_reach_the_decoder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, no_decode: list[int]
) -> None:
    path = tmp_path / "big.png"
    path.write_bytes(png_bomb(20000, 20000))
    monkeypatch.setenv(VAR, "400000000")
    with pytest.raises(BadImageError, match=r"big\.png: not a readable image"):
        read_image(path)
    assert len(no_decode) == 1  # the header passed; the (patched) decoder was asked


@pytest.mark.parametrize("value", ["0", "-5", "lots", "1e9", "12.5", "0x100"])
def test_a_bad_limit_variable_is_refused_naming_it(
    value: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _limit_case(tmp_path, 10)
    monkeypatch.setenv(VAR, value)
    with pytest.raises(ImageLimitError) as info:
        read_image(path)
    assert str(info.value).startswith(f"{VAR}={value!r}: not a whole number") and "\n" not in str(
        info.value
    )


def test_a_bad_limit_variable_is_not_skipped_as_a_bad_sample(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from blindkit.data.folders import ImageFolder
    from blindkit.data.source import BadSampleLog

    _limit_case(tmp_path, 10)
    monkeypatch.setenv(VAR, "0")
    with pytest.raises(ImageLimitError, match=f"^{VAR}='0': "):
        ImageFolder(str(tmp_path)).scan(None, BadSampleLog("skip"))


#: format -> a header cut short (or impossible) after its signature.
CUT: dict[str, Callable[[], bytes]] = {
    "png-signature-and-length": lambda: png_bomb(64, 64)[:12],
    "png-half-ihdr": lambda: png_bomb(64, 64)[:20],
    "png-zero-width": lambda: png_bomb(0, 64),
    "jpeg-soi-only": lambda: b"\xff\xd8",
    "jpeg-cut-in-app0": lambda: jpeg_bomb(64, 64)[:10],
    "jpeg-cut-in-sof": lambda: jpeg_bomb(64, 64)[:24],
    "jpeg-eoi-before-frame": lambda: b"\xff\xd8\xff\xd9",
    "bmp-cut": lambda: bmp_bomb(64, 64)[:20],
    "tiff-le-ifd-past-end": lambda: tiff_bomb(64, 64)[:8],
    "tiff-be-cut-entries": lambda: tiff_bomb(64, 64, ">")[:30],
    "webp-cut-chunk": lambda: webp_vp8x_bomb(64, 64)[:22],
    "webp-vp8-no-start-code": lambda: _riff(b"VP8 ", b"\x00" * 20),
    "webp-unknown-chunk": lambda: _riff(b"ABCD", b"\x00" * 20),
    "gif-cut": lambda: b"GIF89a\x10",
    "pnm-cut": lambda: b"P6\n64",
}


@pytest.mark.parametrize("name", list(CUT))
def test_a_cut_header_is_not_a_readable_image(
    name: str, tmp_path: Path, no_decode: list[int]
) -> None:
    path = tmp_path / f"{name}.png"
    path.write_bytes(CUT[name]())
    with pytest.raises(BadImageError) as info:
        read_image(path)
    assert str(info.value) == f"{path}: not a readable image (corrupt or unsupported format)"
    assert no_decode == []


@pytest.mark.parametrize(
    ("fmt", "native"), [("png", False), ("png", True), ("jpeg-baseline", False), ("tiff-be", False)]
)
def test_remove_refuses_a_bomb_in_one_line(
    fmt: str, native: bool, ckpt: Path, tmp_path: Path, no_decode: list[int]
) -> None:
    path = tmp_path / "bomb.png"
    path.write_bytes(BOMBS[fmt][0](20000, 20000))
    keep = Untouched(path, ckpt)
    size = ("--size", "native") if native else ()
    res = run("remove", path, "--ckpt", ckpt, "--out", tmp_path / "out", *size, "--no-progress")
    line = one_line_error(res, path)
    assert "header claims more pixels" in line and VAR in line, line
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())
    assert no_decode == []
    keep.check()


def test_remove_names_a_bad_limit_variable(
    ckpt: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _limit_case(tmp_path, 10)
    keep = Untouched(path, ckpt)
    monkeypatch.setenv(VAR, "lots")
    res = run("remove", path, "--ckpt", ckpt, "--out", tmp_path / "out", "--no-progress")
    one_line_error(res, VAR)
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())
    keep.check()
