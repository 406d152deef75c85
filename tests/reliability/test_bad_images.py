"""Bad image files against every command that reads images: a correct result or one line.

Images that OpenCV reads (grayscale, RGBA, 16-bit, a JPEG named ``.png``, a TIFF of floats,
a 1-pixel image) must give a correct result; files that are not images (zero bytes, text, a
cut PNG, a header claiming 60000x60000 or 30000x30000 pixels) one ``error:`` line naming the
file. No input file changes.
"""

from __future__ import annotations

import json
import shutil
import struct
import zlib
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
from reliability_helpers import (
    Untouched,
    coco_recipe,
    one_line_error,
    run,
    smooth,
    write_coco,
)


def _chunk(kind: bytes, data: bytes) -> bytes:
    crc = zlib.crc32(kind + data) & 0xFFFFFFFF
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)


def huge_png(side: int) -> bytes:
    """A ~70-byte PNG whose header claims ``side`` x ``side`` RGB pixels."""
    header = struct.pack(">IIBBBBB", side, side, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + _chunk(b"IHDR", header)
        + _chunk(b"IDAT", zlib.compress(b"\x00"))
        + _chunk(b"IEND", b"")
    )


def _encoded(ext: str, arr: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(ext, arr)
    assert ok
    return buf.tobytes()


def _cut_png() -> bytes:
    data = _encoded(".png", smooth(32, 32))
    return data[: len(data) // 2]


#: Files that are not images: name -> bytes.
BROKEN: dict[str, Callable[[], bytes]] = {
    "zero-bytes": lambda: b"",
    "text": lambda: b"this is not an image\n",
    "cut-png": _cut_png,
    "huge-header-60000": lambda: huge_png(60000),
    "huge-header-30000": lambda: huge_png(30000),
    "png-signature-only": lambda: b"\x89PNG\r\n\x1a\n",
    "html": lambda: b"<html><body>404 not found</body></html>",
}

#: Images that must be read: name -> (bytes, height, width).
GOOD: dict[str, Callable[[], tuple[bytes, int, int]]] = {
    "gray": lambda: (_encoded(".png", smooth(24, 40)[:, :, 0]), 24, 40),
    "rgba": lambda: (
        _encoded(".png", np.dstack([smooth(32, 32), np.full((32, 32), 128, np.uint8)])),
        32,
        32,
    ),
    "16-bit": lambda: (_encoded(".png", smooth(32, 32).astype(np.uint16) * 257), 32, 32),
    "16-bit-gray": lambda: (
        _encoded(".png", smooth(16, 16)[:, :, 0].astype(np.uint16) * 257),
        16,
        16,
    ),
    "jpeg-named-png": lambda: (_encoded(".jpg", smooth(32, 48)), 32, 48),
    "float-tiff": lambda: (_encoded(".tiff", smooth(32, 32).astype(np.float32) / 255), 32, 32),
    "one-pixel": lambda: (_encoded(".png", smooth(1, 1)), 1, 1),
    "odd-size": lambda: (_encoded(".png", smooth(13, 7)), 13, 7),
}


@pytest.mark.parametrize("name", list(BROKEN))
def test_remove_refuses_a_file_that_is_not_an_image(name: str, ckpt: Path, tmp_path: Path) -> None:
    path = tmp_path / f"{name}.png"
    path.write_bytes(BROKEN[name]())
    keep = Untouched(path, ckpt)
    res = run("remove", path, "--ckpt", ckpt, "--out", tmp_path / "out", "--no-progress")
    one_line_error(res, path)
    assert not list((tmp_path / "out").glob("*")) if (tmp_path / "out").exists() else True
    keep.check()


@pytest.mark.parametrize("name", list(GOOD))
def test_remove_reads_every_image_opencv_reads(name: str, ckpt: Path, tmp_path: Path) -> None:
    data, h, w = GOOD[name]()
    path = tmp_path / f"{name}.png"
    path.write_bytes(data)
    keep = Untouched(path, ckpt)
    res = run("remove", path, "--ckpt", ckpt, "--out", tmp_path / "out", "--no-progress")
    assert res.code == 0 and "Traceback" not in res.err, res.err
    out = cv2.imread(str(tmp_path / "out" / f"{name}.png"), cv2.IMREAD_UNCHANGED)
    assert out is not None and out.shape[:2] == (h, w) and out.dtype == np.uint8
    keep.check()


def test_remove_of_a_folder_skips_what_is_not_an_image(ckpt: Path, tmp_path: Path) -> None:
    src = tmp_path / "photos"
    src.mkdir()
    cv2.imwrite(str(src / "a.png"), smooth(32, 32))
    (src / "notes.txt").write_text("not an image")
    (src / "sub.png").mkdir()  # a folder with an image suffix
    keep = Untouched(src, ckpt)
    res = run("remove", src, "--ckpt", ckpt, "--out", tmp_path / "out", "--no-progress")
    assert res.code == 0 and "Traceback" not in res.err, res.err
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.png"]
    keep.check()


def _broken_coco(tmp_path: Path, name: str) -> tuple[Path, Path]:
    root = write_coco(tmp_path / "coco")
    bad = root / "images" / "0000.png"  # an image with a car
    bad.write_bytes(BROKEN[name]())
    return root, bad


def _error_or_skip(res, bad: Path) -> None:
    """One line naming the file, or a success whose warning names the skipped file."""
    assert "Traceback" not in res.err, res.err
    if res.code != 0:
        one_line_error(res, bad)
    else:
        assert str(bad) in res.err or bad.name in res.err, res.err


@pytest.mark.parametrize("name", list(BROKEN))
def test_data_preview_names_a_broken_image(name: str, tmp_path: Path) -> None:
    root, bad = _broken_coco(tmp_path, name)
    recipe = coco_recipe(root, tmp_path / "r.yaml")
    keep = Untouched(root, recipe)
    res = run(
        "data", "preview", "--config", recipe, "--out", tmp_path / "p.png", "--n", "2", "--verify"
    )
    _error_or_skip(res, bad)
    keep.check()


@pytest.mark.parametrize("name", ["zero-bytes", "cut-png", "huge-header-60000", "html"])
def test_overlay_set_names_a_broken_image(name: str, tmp_path: Path) -> None:
    root, bad = _broken_coco(tmp_path, name)
    keep = Untouched(root)
    res = run(
        "data",
        "overlay-set",
        *("--annotations", root / "ann.json", "--images", root / "images"),
        *("--classes", "car", "--size", "32", "--n", "2", "--held-out-fraction", "0.99"),
        *("--min-area", "16", "--out", tmp_path / "set", "--no-progress"),
    )
    _error_or_skip(res, bad)
    keep.check()


@pytest.mark.parametrize("name", ["zero-bytes", "text", "cut-png", "huge-header-60000"])
@pytest.mark.parametrize("folder", ["clean", "overlay", "mask"])
def test_evaluate_names_a_broken_image_of_the_overlay_set(
    name: str, folder: str, ckpt: Path, overlay_set: Path, tmp_path: Path
) -> None:
    copy = tmp_path / "set"
    shutil.copytree(overlay_set, copy)
    bad = copy / folder / "000001.png"
    bad.write_bytes(BROKEN[name]())
    keep = Untouched(copy, ckpt)
    res = run("evaluate", "--ckpt", ckpt, "--overlay-set", copy, "--out", tmp_path / "out")
    one_line_error(res, bad)
    assert not (tmp_path / "out" / "metrics.json").exists()
    keep.check()


def _manifest(copy: Path, edit: Callable[[dict], None]) -> None:
    path = copy / "manifest.json"
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))


MANIFESTS: dict[str, Callable[[dict], None]] = {
    "no-samples": lambda d: d.pop("samples"),
    "samples-not-a-list": lambda d: d.update(samples="x"),
    "sample-not-a-dict": lambda d: d["samples"].__setitem__(0, 7),
    "missing-file": lambda d: d["samples"][0].update(clean="clean/999999.png"),
    "absolute-path": lambda d: d["samples"][0].update(clean="/etc/hostname"),
    "parent-path": lambda d: d["samples"][0].update(clean="../../outside.png"),
    "class-name-int": lambda d: d["samples"][0].update(class_name=3),
    "size-string": lambda d: d.update(size="big"),
    "version-99": lambda d: d.update(blindkit_overlay_set=99),
}


@pytest.mark.parametrize("name", list(MANIFESTS))
def test_evaluate_refuses_a_malformed_manifest(
    name: str, ckpt: Path, overlay_set: Path, tmp_path: Path
) -> None:
    copy = tmp_path / "set"
    shutil.copytree(overlay_set, copy)
    _manifest(copy, MANIFESTS[name])
    keep = Untouched(copy, ckpt)
    res = run("evaluate", "--ckpt", ckpt, "--overlay-set", copy, "--out", tmp_path / "out")
    one_line_error(res, copy)
    keep.check()


def test_evaluate_refuses_a_manifest_that_is_not_json(
    ckpt: Path, overlay_set: Path, tmp_path: Path
) -> None:
    copy = tmp_path / "set"
    shutil.copytree(overlay_set, copy)
    (copy / "manifest.json").write_bytes(b"\xff\xfe{not json")
    res = run("evaluate", "--ckpt", ckpt, "--overlay-set", copy, "--out", tmp_path / "out")
    one_line_error(res, copy / "manifest.json")


def _float_tiff(value: float, channels: int, dtype: type = np.float32) -> bytes:
    """A float TIFF of smooth pixels in [0, 1] with one pixel set to ``value``."""
    arr = smooth(16, 16).astype(dtype) / 255
    if channels == 4:
        arr = np.dstack([arr, np.full((16, 16), 0.5, dtype)])
    elif channels == 1:
        arr = np.ascontiguousarray(arr[:, :, 0])
    arr[5, 7] = value
    return _encoded(".tiff", arr)


def _read_nonfinite(reader: str, path: Path) -> None:
    from blindkit.data.io import read_image, read_rgba
    from blindkit.data.masks import read_mask

    {"read_image": read_image, "read_rgba": read_rgba, "read_mask": read_mask}[reader](path)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
@pytest.mark.parametrize(
    ("reader", "channels"), [("read_image", 3), ("read_rgba", 4), ("read_mask", 1)]
)
def test_a_float_tiff_with_nan_or_inf_is_refused_by_name(
    reader: str, channels: int, value: float, tmp_path: Path
) -> None:
    from blindkit.data.errors import DataError

    path = tmp_path / "float.tiff"
    path.write_bytes(_float_tiff(value, channels))
    keep = Untouched(path)
    with pytest.raises(DataError) as info:
        _read_nonfinite(reader, path)
    assert str(info.value) == f"{path}: holds NaN or infinite pixels"
    keep.check()


def test_a_float64_tiff_with_nan_is_refused(tmp_path: Path) -> None:
    from blindkit.data.errors import BadImageError
    from blindkit.data.io import read_image

    path = tmp_path / "double.tif"
    path.write_bytes(_float_tiff(float("nan"), 3, np.float64))
    with pytest.raises(BadImageError, match=r"double\.tif: holds NaN or infinite pixels"):
        read_image(path)


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_remove_refuses_a_nan_tiff_in_one_line(value: float, ckpt: Path, tmp_path: Path) -> None:
    path = tmp_path / "nan.tiff"
    path.write_bytes(_float_tiff(value, 3))
    keep = Untouched(path, ckpt)
    res = run("remove", path, "--ckpt", ckpt, "--out", tmp_path / "out", "--no-progress")
    line = one_line_error(res, path)
    assert "holds NaN or infinite pixels" in line, line
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())
    keep.check()


def test_a_coco_image_with_nan_is_named_by_preview(tmp_path: Path) -> None:
    root = write_coco(tmp_path / "coco")
    bad = root / "images" / "0000.png"  # a float TIFF named .png, with a car on it
    bad.write_bytes(_float_tiff(float("nan"), 3))
    recipe = coco_recipe(root, tmp_path / "r.yaml")
    keep = Untouched(root, recipe)
    res = run("data", "preview", "--config", recipe, "--out", tmp_path / "p.png", "--verify")
    line = one_line_error(res, bad)
    assert "holds NaN or infinite pixels" in line, line
    assert not (tmp_path / "p.png").exists()
    keep.check()
