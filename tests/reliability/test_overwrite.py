"""No command replaces a file it did not write in this run unless ``--overwrite`` (issue 29).

For each command that writes files (``remove``, ``evaluate``, ``data overlay-set``,
``data preview``, ``data carpark``) an earlier output is refused before any work: exit 2, one
line naming the file (or folder) and ``--overwrite``, and every file as it was. Names that
are not UTF-8 are refused the same way. With ``--overwrite`` the file is replaced and the
other files beside it are kept. (``export --out`` is checked with the export tests.)
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest
from reliability_helpers import (
    NON_UTF8,
    TINY_RECIPE,
    Untouched,
    one_line_error,
    overlay_set_argv,
    run,
    smooth,
    write_coco,
)

from blindkit.images import encode

Case = Callable[[Path, Path, Path, str], tuple[list[str | Path], Path, Path]]


def _png(path: Path, seed: int = 0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(encode(smooth(32, 32, seed), ".png"))
    return path


def _name(stem: str, kind: str) -> str:
    return stem if kind == "ascii" else os.fsdecode(stem.encode() + NON_UTF8)


def _remove(tmp: Path, ckpt: Path, overlay_set: Path, kind: str) -> tuple[list, Path, Path]:
    image = _png(tmp / "a.png")  # a non-UTF-8 input name: see test_write_paths
    out = tmp / _name("out", kind)
    earlier = _png(out / "a.png", seed=1)
    argv = ["remove", image, "--ckpt", ckpt, "--out", out, "--workers", "0", "--no-progress"]
    return argv, earlier, image


def _evaluate(tmp: Path, ckpt: Path, overlay_set: Path, kind: str) -> tuple[list, Path, Path]:
    out = tmp / _name("ev", kind)
    out.mkdir()
    (out / "metrics.json").write_text("{}\n")
    argv = ["evaluate", "--ckpt", ckpt, "--overlay-set", overlay_set, "--out", out]
    return [*argv, "--no-progress"], out / "metrics.json", overlay_set


def _overlay_set(folder: str) -> Case:
    def case(tmp: Path, ckpt: Path, overlay_set: Path, kind: str) -> tuple[list, Path, Path]:
        coco = write_coco(tmp / "coco", n=4)
        out = tmp / _name("set", kind)
        earlier = out / folder
        if folder == "manifest.json":
            out.mkdir()
            earlier.write_text("{}")
        else:
            _png(earlier / "000000.png")
        return overlay_set_argv(coco, out), earlier, coco

    return case


def _preview(tmp: Path, ckpt: Path, overlay_set: Path, kind: str) -> tuple[list, Path, Path]:
    earlier = _png(tmp / f"{_name('pv', kind)}.png")
    return ["data", "preview", "--config", TINY_RECIPE, "--out", earlier], earlier, earlier


def _carpark(what: str) -> Case:
    def case(tmp: Path, ckpt: Path, overlay_set: Path, kind: str) -> tuple[list, Path, Path]:
        out = tmp / _name("cp", kind)
        argv = ["data", "carpark", "--out", out, "--size", "8", "--runs", "D1T1", "--quiet"]
        if what == "run":
            earlier = _png(out / "D1T1" / "centre" / "images" / "000000.png")
            return argv, out / "D1T1", earlier
        earlier = _png(out / "preview.png")
        return [*argv, "--preview"], earlier, earlier

    return case


CASES: dict[str, Case] = {
    "remove": _remove,
    "evaluate": _evaluate,
    "overlay-set-manifest": _overlay_set("manifest.json"),
    "overlay-set-folder": _overlay_set("clean"),
    "preview": _preview,
    "carpark-run": _carpark("run"),
    "carpark-preview": _carpark("preview"),
}


@pytest.mark.parametrize("kind", ["ascii", "non-utf8"])
@pytest.mark.parametrize("command", sorted(CASES))
def test_existing_output_refused_without_overwrite(
    command: str, kind: str, tmp_path: Path, ckpt: Path, overlay_set: Path
) -> None:
    """Exit 2 before any work, one line naming the earlier output and ``--overwrite``."""
    argv, earlier, source = CASES[command](tmp_path, ckpt, overlay_set, kind)
    keep = Untouched(tmp_path, ckpt, overlay_set)
    res = run(*argv)
    line = one_line_error(res, earlier)
    assert "--overwrite" in line, line
    keep.check()
    assert source.exists()
    hidden = [p for p in tmp_path.rglob(".*") if ".writing-" in p.name or ".partial" in p.name]
    assert hidden == []


def test_preview_overwrite_replaces_only_its_file(tmp_path: Path) -> None:
    """``data preview --overwrite`` replaces ``--out``; the file beside it is kept."""
    earlier = _png(tmp_path / "pv.png")
    beside = _png(tmp_path / "other.png", seed=2)
    keep = Untouched(beside)
    old = earlier.read_bytes()
    res = run(
        "data", "preview", "--config", TINY_RECIPE, "--n", "2", "--out", earlier, "--overwrite"
    )
    assert res.code == 0, res.err[-2000:]
    assert earlier.read_bytes() != old and earlier.read_bytes()[:4] == b"\x89PNG"
    keep.check()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other.png", "pv.png"]


def test_remove_overwrite_replaces_only_its_outputs(tmp_path: Path, ckpt: Path) -> None:
    """``remove --overwrite`` replaces ``OUT/a.png``; ``OUT/notes.txt`` is kept."""
    image = _png(tmp_path / "a.png")
    earlier = _png(tmp_path / "out" / "a.png", seed=1)
    notes = tmp_path / "out" / "notes.txt"
    notes.write_text("mine")
    keep = Untouched(notes, image)
    old = earlier.read_bytes()
    res = run(
        "remove",
        image,
        "--ckpt",
        ckpt,
        "--out",
        "out",
        "--workers",
        "0",
        "--no-progress",
        "--overwrite",
    )
    assert res.code == 0, res.err[-2000:]
    assert earlier.read_bytes() != old
    keep.check()
