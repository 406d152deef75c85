r"""Reading files whose names are not UTF-8: images, cut-outs, masks, folder listings, COCO.

A POSIX name is bytes; Python hands a non-UTF-8 one over surrogate-escaped (``"caf\udce9"``),
which OpenCV cannot take (it crashes). Every reader here reads through Python and decodes from
memory, so such a file is read like any other, and every message names it in its printable
form (``caf\xe9``), never with a raw surrogate that a terminal cannot print. No input changes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from reliability_helpers import (
    NON_UTF8,
    Untouched,
    coco_recipe,
    non_utf8,
    one_line_error,
    run,
    run_process,
    smooth,
    write_coco,
)

from blindkit.data.class_sets import ClassSet
from blindkit.data.coco import CocoInstances
from blindkit.data.errors import AnnotationError, BadImageError, DataError, MaskError
from blindkit.data.folders import CutoutFolder, ImageFolder, MaskFolder, list_images
from blindkit.data.io import is_image_file, read_image, read_rgba
from blindkit.data.masks import read_mask
from blindkit.data.source import BadSampleLog
from blindkit.files import shown

SHOWN = shown(NON_UTF8)  # caf\xe9-\xff


def _png(arr: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", arr)
    assert ok
    return buf.tobytes()


def _image(path: Path, h: int = 32, w: int = 32, seed: int = 0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(_png(smooth(h, w, seed)))
    return path


def _square_mask(path: Path, size: int = 32) -> Path:
    m = np.zeros((size, size), np.uint8)
    m[8:24, 8:24] = 255
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(_png(m))
    return path


def _cutout(path: Path) -> Path:
    alpha = np.zeros((32, 32), np.uint8)
    alpha[6:26, 6:26] = 255
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(_png(np.dstack([smooth(32, 32), alpha])))
    return path


def _printable(msg: str) -> None:
    """One line, the name shown escaped, and no raw surrogate (a terminal prints it)."""
    assert "\n" not in msg and SHOWN in msg, msg
    msg.encode("utf-8")  # raises on a lone surrogate


@pytest.mark.parametrize("kind", ["str", "bytes", "path"])
def test_an_image_with_a_non_utf8_name_is_read(kind: str, tmp_path: Path) -> None:
    path = _image(non_utf8(tmp_path, "img", ".png"), 24, 40)
    keep = Untouched(path)
    arg = {"str": str(path), "bytes": os.fsencode(path), "path": path}[kind]
    assert tuple(read_image(arg).shape) == (3, 24, 40)
    assert is_image_file(arg)
    keep.check()


def _nan_tiff() -> bytes:
    arr = smooth(8, 8).astype(np.float32) / 255
    arr[1, 1] = np.nan
    ok, buf = cv2.imencode(".tiff", arr)
    assert ok
    return buf.tobytes()


#: bad file content -> the reason its message gives (``None``: no file; ``folder``: a folder).
BROKEN = {
    "missing": (None, "file not found"),
    "folder": (None, "not a regular file"),
    "empty": (b"", "not a readable image"),
    "text": (b"hello", "not a readable image"),
    "bomb": (
        b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00N \x00\x00N \x08\x02\x00\x00\x00",
        "header claims more pixels",
    ),
    "nan": (_nan_tiff(), "holds NaN or infinite pixels"),
}


@pytest.mark.parametrize("reader", ["image", "mask"])
@pytest.mark.parametrize("name", list(BROKEN))
def test_a_broken_file_with_a_non_utf8_name_is_named_printably(
    name: str, reader: str, tmp_path: Path
) -> None:
    path = non_utf8(tmp_path, "bad", ".png")
    content, why = BROKEN[name]
    if name == "folder":
        path.mkdir()
    elif content is not None:
        path.write_bytes(content)
    keep = Untouched(tmp_path)
    error = BadImageError if reader == "image" else MaskError
    with pytest.raises(error) as info:
        (read_image if reader == "image" else read_mask)(path)
    assert str(info.value).startswith(f"{shown(path)}: {why}"), str(info.value)
    _printable(str(info.value))
    keep.check()


def test_a_cutout_and_a_mask_with_non_utf8_names_are_read(tmp_path: Path) -> None:
    cut = _cutout(non_utf8(tmp_path, "cut", ".png"))
    mask = _square_mask(non_utf8(tmp_path, "mask", ".png"))
    keep = Untouched(tmp_path)
    rgb, alpha = read_rgba(cut)
    assert alpha is not None and tuple(rgb.shape) == (3, 32, 32) and float(alpha.max()) == 1.0
    assert float(read_mask(os.fsencode(mask)).sum()) == 16 * 16
    keep.check()


@pytest.mark.parametrize("root", ["plain", "non-utf8", "bytes"])
def test_a_folder_listing_takes_non_utf8_names(root: str, tmp_path: Path) -> None:
    folder = tmp_path / "imgs" if root == "plain" else non_utf8(tmp_path, "imgs")
    a = _image(folder / "a.png")
    b = _image(non_utf8(folder, "b", ".png"))
    c = _image(non_utf8(folder / os.fsdecode(b"sub\xff"), "c", ".jpg"))
    (folder / os.fsdecode(b"notes\xff.txt")).write_bytes(b"not an image")
    keep = Untouched(folder)
    arg = os.fsencode(folder) if root == "bytes" else folder
    assert list_images(arg) == sorted([a, b, c])
    assert list_images(arg, recursive=False) == sorted([a, b])
    keep.check()


def test_an_image_folder_with_non_utf8_names_scans_and_loads(tmp_path: Path) -> None:
    folder = non_utf8(tmp_path, "bg")
    _image(non_utf8(folder, "x", ".png"), 16, 20)
    _image(folder / "y.png")
    keep = Untouched(folder)
    src = ImageFolder(str(folder))
    index = src.scan(None, BadSampleLog())
    assert len(index.backgrounds) == 2
    assert tuple(src.load_image(index.backgrounds[0]).shape) == (3, 16, 20)
    assert src.name == shown(folder.name)
    keep.check()


def test_a_cutout_folder_with_non_utf8_class_and_file_names(tmp_path: Path) -> None:
    root = tmp_path / "cutouts"
    cls = os.fsdecode(b"car" + NON_UTF8)
    _cutout(non_utf8(root / cls, "c1", ".png"))
    _cutout(root / cls / "c2.png")
    keep = Untouched(root)
    src = CutoutFolder(str(root))
    assert src.list_categories() == [shown(cls)]  # a class name is printable text
    index = src.scan(ClassSet(names=[shown(cls)]), BadSampleLog())
    assert len(index.objects) == 2
    for obj in index.objects:
        (rgb, mask) = src.load_objects(obj.image, [obj])[0]
        assert rgb.shape[0] == 3 and float(mask.max()) > 0
    keep.check()


def test_a_cutout_without_alpha_is_named_printably(tmp_path: Path) -> None:
    root = tmp_path / "cutouts"
    _image(non_utf8(root, "flat", ".png"))
    keep = Untouched(root)
    src = CutoutFolder(str(root), class_name="car")
    (problem,) = src.check(ClassSet(names=["car"]))
    assert "cut-out has no alpha channel" in problem
    _printable(problem)
    (obj,) = src.scan(ClassSet(names=["car"]), BadSampleLog()).objects
    with pytest.raises(BadImageError) as info:
        src.load_objects(obj.image, [obj])
    _printable(str(info.value))
    keep.check()


def _mask_folder(tmp_path: Path) -> tuple[Path, Path]:
    """Six images; the even ones have a ``glass`` mask; image and mask names are not UTF-8."""
    img, mask = tmp_path / "faces" / "img", tmp_path / "faces" / "mask"
    for i in range(6):
        stem = os.fsdecode(f"{i}".encode() + NON_UTF8)
        _image(img / f"{stem}.png", seed=i)
        if i % 2 == 0:
            _square_mask(mask / f"{stem}_glass.png")
    return img, mask


def test_a_mask_folder_with_non_utf8_ids_scans_and_loads(tmp_path: Path) -> None:
    img, mask = _mask_folder(tmp_path)
    keep = Untouched(tmp_path / "faces")
    src = MaskFolder(str(img), str(mask), min_area=4)
    assert src.list_categories() == ["glass"]
    index = src.scan(ClassSet(names=["glass"]), BadSampleLog())
    assert (len(index.naturals), len(index.backgrounds), len(index.objects)) == (3, 3, 3)
    nat = index.naturals[0]
    assert float(src.load_class_mask(nat, (32, 32)).sum()) == 16 * 16
    (rgb, m) = src.load_objects(nat, [index.objects[0]])[0]
    assert rgb.shape[0] == 3 and float(m.max()) == 1.0
    assert src.check(ClassSet(names=["glass"])) == []
    keep.check()


@pytest.mark.parametrize("case", ["unnamed", "no-image-id", "corrupt", "wrong-size"])
def test_a_bad_non_utf8_mask_is_named_printably(case: str, tmp_path: Path) -> None:
    img, mask = _mask_folder(tmp_path)
    bad = {
        "unnamed": non_utf8(mask, "nounderscore", ".png"),
        "no-image-id": non_utf8(mask, "77_", "_glass.png"),
        "corrupt": mask / os.fsdecode(b"1" + NON_UTF8 + b"_glass.png"),
        "wrong-size": mask / os.fsdecode(b"3" + NON_UTF8 + b"_glass.png"),
    }[case]
    if case == "corrupt":
        bad.write_bytes(b"not a png")
    else:
        _square_mask(bad, 16 if case == "wrong-size" else 32)
    keep = Untouched(tmp_path / "faces")
    src = MaskFolder(str(img), str(mask), min_area=4)
    problems = src.check(ClassSet(names=["glass"]))
    assert len(problems) == 1 and shown(bad) in problems[0], problems
    _printable(problems[0])
    if case != "wrong-size":
        with pytest.raises(MaskError) as info:
            src.scan(ClassSet(names=["glass"]), BadSampleLog())
        assert str(info.value).startswith(shown(bad)), str(info.value)
        _printable(str(info.value))
    keep.check()


def _coco_non_utf8_image(tmp_path: Path, image_dir: str = "images") -> tuple[Path, Path]:
    """A tiny COCO folder whose image 0 (with a car) has a name that is not UTF-8."""
    root = write_coco(tmp_path / "coco")
    if image_dir != "images":
        (root / "images").rename(root / image_dir)
    name = os.fsdecode(b"0000" + NON_UTF8 + b".png")
    (root / image_dir / "0000.png").rename(root / image_dir / name)
    ann = json.loads((root / "ann.json").read_text())
    ann["images"][0]["file_name"] = name  # json writes the surrogates as \udcXX escapes
    (root / "ann.json").write_text(json.dumps(ann))
    return root, root / image_dir / name


@pytest.mark.parametrize("image_dir", ["images", os.fsdecode(b"images" + NON_UTF8)])
def test_coco_reads_non_utf8_image_names_and_folders(image_dir: str, tmp_path: Path) -> None:
    root, image = _coco_non_utf8_image(tmp_path, image_dir)
    keep = Untouched(root)
    src = CocoInstances(str(root / "ann.json"), str(root / image_dir), min_area=16)
    index = src.scan(ClassSet(names=["car"]), BadSampleLog())
    (ref,) = [r for r in index.naturals if r.image_id == "0"]
    assert Path(ref.path) == image and tuple(src.load_image(ref).shape) == (3, 48, 48)
    assert float(src.load_natural(ref)[1].sum()) > 0
    keep.check()


@pytest.mark.parametrize("case", ["missing", "corrupt"])
def test_coco_names_a_bad_non_utf8_image_printably(case: str, tmp_path: Path) -> None:
    root, image = _coco_non_utf8_image(tmp_path)
    if case == "missing":
        image.unlink()
    else:
        image.write_bytes(b"\x89PNG\r\n\x1a\n")
    keep = Untouched(root)
    src = CocoInstances(str(root / "ann.json"), str(root / "images"), min_area=16)
    with pytest.raises(DataError) as info:
        index = src.scan(ClassSet(names=["car"]), BadSampleLog())
        for ref in index.naturals:
            src.load_image(ref)
    assert str(info.value).startswith(shown(image)), str(info.value)
    _printable(str(info.value))
    keep.check()


def test_coco_names_a_non_utf8_annotation_file_printably(tmp_path: Path) -> None:
    ann = non_utf8(tmp_path, "ann", ".json")
    ann.write_bytes(b"{not json")
    with pytest.raises(AnnotationError) as info:
        CocoInstances(str(ann), str(tmp_path)).scan(ClassSet(names=["car"]), BadSampleLog())
    assert str(info.value).startswith(f"{shown(ann)}: not valid JSON")
    _printable(str(info.value))


def _mask_recipe(img: Path, mask: Path, path: Path, extra: str = "") -> Path:
    path.write_text(
        "blindkit_recipe: 1\n"
        "data:\n"
        "  class_path: blind-pairs\n"
        "  init_args:\n"
        "    sources:\n"
        "      - class_path: mask-folder\n"
        f"        init_args: {{image_dir: {img}, mask_dir: {mask}, min_area: 4}}\n"
        "    class_set: {class_path: classes, init_args: {names: [glass]}}\n"
        "    image_size: 32\n"
        "    batch_size: 2\n"
        "    held_out: {class_path: blindkit.data.source.HeldOutSplit, init_args: {fraction: 0}}\n"
        f"{extra}"
    )
    return path


def _plain_ids_mask_folder(tmp_path: Path) -> tuple[Path, Path]:
    """Image names in UTF-8 (the recipe names only the folders); one mask name is not."""
    img, mask = tmp_path / "faces" / "img", tmp_path / "faces" / "mask"
    for i in range(6):
        _image(img / f"{i}.png", seed=i)
        if i % 2 == 0:
            _square_mask(mask / f"{i}_glass.png")
    return img, mask


@pytest.mark.parametrize("command", ["preview", "validate"])
def test_cli_names_a_non_utf8_mask_file_in_one_line(command: str, tmp_path: Path) -> None:
    img, mask = _plain_ids_mask_folder(tmp_path)
    bad = _square_mask(mask / os.fsdecode(b"9" + NON_UTF8 + b"_glass.png"))  # no image 9
    recipe = _mask_recipe(img, mask, tmp_path / "r.yaml")
    keep = Untouched(tmp_path / "faces", recipe)
    if command == "preview":
        res = run("data", "preview", "--config", recipe, "--out", tmp_path / "p.png", "--n", "2")
        assert not (tmp_path / "p.png").exists()
    else:
        res = run("recipe", "validate", recipe)
    line = one_line_error(res, bad)
    assert "names image id" in line, line
    keep.check()


def test_cli_preview_skips_a_non_utf8_mask_in_a_real_process(tmp_path: Path) -> None:
    img, mask = _plain_ids_mask_folder(tmp_path)
    bad = mask / os.fsdecode(b"2_glass" + NON_UTF8 + b".png")  # class "glass\xe9-\xff": unused
    _square_mask(bad)
    corrupt = mask / os.fsdecode(b"4" + NON_UTF8 + b"_glass.png")  # no image of that id
    corrupt.write_bytes(b"garbage")
    recipe = _mask_recipe(img, mask, tmp_path / "r.yaml", "    on_bad_sample: skip\n")
    keep = Untouched(tmp_path / "faces", recipe)
    res = run_process(
        "data", "preview", "--config", recipe, "--out", tmp_path / "p.png", "--n", "2"
    )
    assert res.code == 0 and "Traceback" not in res.err, res.err[-2000:]
    assert shown(corrupt) in res.err and "skipped 1 bad sample" in res.err, res.err[-2000:]
    assert cv2.imread(str(tmp_path / "p.png")) is not None
    keep.check()


def test_cli_preview_selects_a_non_utf8_mask_class_by_its_printable_name(
    tmp_path: Path,
) -> None:
    img, mask = tmp_path / "faces" / "img", tmp_path / "faces" / "mask"
    for i in range(6):
        _image(img / f"{i}.png", seed=i)
        if i % 2 == 0:
            _square_mask(mask / os.fsdecode(f"{i}_glass".encode() + NON_UTF8 + b".png"))
    recipe = _mask_recipe(img, mask, tmp_path / "r.yaml")
    recipe.write_text(recipe.read_text().replace("[glass]", f"['glass{SHOWN}']"))
    keep = Untouched(tmp_path / "faces", recipe)
    res = run("data", "preview", "--config", recipe, "--out", tmp_path / "p.png", "--n", "2")
    assert res.code == 0 and "Traceback" not in res.err, res.err[-2000:]
    assert "3 natural (Z_c'), 3 cut-outs" in res.out + res.err, res.out + res.err
    keep.check()


def test_cli_preview_reads_a_coco_image_with_a_non_utf8_name(tmp_path: Path) -> None:
    root, image = _coco_non_utf8_image(tmp_path)
    recipe = coco_recipe(root, tmp_path / "r.yaml")
    keep = Untouched(root, recipe)
    res = run("data", "preview", "--config", recipe, "--out", tmp_path / "p.png", "--verify")
    assert res.code == 0 and "Traceback" not in res.err, res.err[-2000:]
    assert (tmp_path / "p.png").is_file()
    image.write_bytes(b"GIF89a")  # now broken: named in one line
    keep = Untouched(root, recipe, tmp_path / "p.png")
    res = run("data", "preview", "--config", recipe, "--out", tmp_path / "q.png", "--verify")
    one_line_error(res, image)
    keep.check()


def test_cli_remove_reads_a_non_utf8_input_in_a_real_process(ckpt: Path, tmp_path: Path) -> None:
    src = _image(non_utf8(tmp_path, "in", ".png"))
    keep = Untouched(src, ckpt)
    res = run_process("remove", os.fsencode(src), "--ckpt", ckpt, "--out", tmp_path / "out")
    assert res.code == 0 and "Traceback" not in res.err, res.err[-2000:]
    (out,) = (tmp_path / "out").iterdir()
    assert out.name == os.fsdecode(b"in" + NON_UTF8 + b".png")
    keep.check()
