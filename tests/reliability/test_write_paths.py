"""Writing under any name the OS takes, and cleaning what a killed run left (issue 29).

A file or folder name that is not UTF-8 is a valid POSIX name: the commands that write
images (``remove``, ``evaluate``, ``data overlay-set``, ``data preview``) once handed it to
OpenCV, which crashed the process (exit 139). These cases run in a subprocess, with bytes
arguments, and accept exit 0 or 2, never a signal; the outputs keep the bytes of their names.

Staging folders (``.NAME.writing-PID-xxxx``...) of a killed run are removed by the next run of
the same command for the same target, with one note; another target's are kept.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from reliability_helpers import (
    NON_UTF8,
    TINY_RECIPE,
    Untouched,
    one_line_error,
    overlay_set_argv,
    run,
    run_process,
    smooth,
    write_coco,
)

from blindkit.files import FileError, shown
from blindkit.images import encode, write_png, write_uint8
from blindkit.outputs import remove_stale, sibling


def _dead_pid() -> int:
    """The id of a process that has ended (and was reaped)."""
    proc = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        check=True,
        capture_output=True,
        text=True,
    )
    return int(proc.stdout)


def _png(path: Path, seed: int = 0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(encode(smooth(32, 32, seed), ".png"))
    return path


def _b(path: Path) -> bytes:
    return os.fsencode(path)


# -- the image writer: in memory, through the file layer ---------------------------------


@pytest.mark.parametrize("kind", ["str", "bytes"])
def test_write_uint8_takes_non_utf8_names(tmp_path: Path, kind: str) -> None:
    """``write_uint8`` never gives OpenCV the name: a non-UTF-8 one is written as it is."""
    raw = _b(tmp_path) + b"/img" + NON_UTF8 + b".png"
    path = write_uint8(raw if kind == "bytes" else os.fsdecode(raw), smooth(8, 8))
    assert os.fsencode(path) == raw
    assert os.listdir(_b(tmp_path)) == [b"img" + NON_UTF8 + b".png"]
    back = cv2.imdecode(np.fromfile(path, np.uint8), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(back, smooth(8, 8))


@pytest.mark.parametrize("suffix", [".nope", "", ".p\udcffg"])
def test_write_uint8_refuses_unknown_suffixes(tmp_path: Path, suffix: str) -> None:
    """A suffix OpenCV has no writer for is one error naming the file; nothing is written."""
    target = tmp_path / f"img{suffix}"
    with pytest.raises(FileError) as info:
        write_uint8(target, smooth(8, 8))
    assert shown(target) in str(info.value) and "\n" not in str(info.value)
    assert list(tmp_path.iterdir()) == []


def test_write_png_refuses_without_overwrite(tmp_path: Path) -> None:
    """``overwrite=False`` refuses an existing file, naming it and ``--overwrite``."""
    import torch

    target = _png(tmp_path / "a.png")
    before = Untouched(target)
    with pytest.raises(FileError, match="--overwrite"):
        write_png(target, torch.zeros(3, 8, 8), overwrite=False)
    before.check()


# -- commands on non-UTF-8 names, in a subprocess (no signal, the right output names) -----


def test_remove_non_utf8_out(ckpt: Path, tmp_path: Path) -> None:
    """``remove --out`` a non-UTF-8 folder: exit 0, ``OUT/a.png`` written, no staging left."""
    image = _png(tmp_path / "a.png")
    out = _b(tmp_path) + b"/out" + NON_UTF8
    keep = Untouched(image, ckpt)
    res = run_process(
        "remove",
        _b(image),
        "--ckpt",
        ckpt,
        "--out",
        out,
        "--workers",
        "0",
        "--no-progress",
        cwd=tmp_path,
    )
    assert res.code == 0, res.err[-2000:]
    assert "Traceback" not in res.err
    assert os.listdir(out) == [b"a.png"]
    assert shown(out) in res.out
    assert [n for n in os.listdir(_b(tmp_path)) if n.startswith(b".")] == []
    keep.check()


def test_remove_non_utf8_input_file(ckpt: Path, tmp_path: Path) -> None:
    """A non-UTF-8 input file: exit 0 and the output keeps the input name's bytes."""
    image = _png(Path(os.fsdecode(_b(tmp_path) + b"/in" + NON_UTF8 + b".png")))
    keep = Untouched(image, ckpt)
    res = run_process(
        "remove",
        _b(image),
        "--ckpt",
        ckpt,
        "--out",
        "out",
        "--workers",
        "0",
        "--no-progress",
        cwd=tmp_path,
    )
    assert res.code in (0, 2), res.err[-2000:]
    assert res.code == 0, res.err[-2000:]
    assert os.listdir(_b(tmp_path / "out")) == [b"in" + NON_UTF8 + b".png"]
    keep.check()


def test_remove_non_utf8_input_folder(ckpt: Path, tmp_path: Path) -> None:
    """A folder with a non-UTF-8 name holding ``b.png``: exit 0, ``OUT/b.png`` written."""
    folder = _b(tmp_path) + b"/dir" + NON_UTF8
    _png(Path(os.fsdecode(folder + b"/b.png")))
    keep = Untouched(Path(os.fsdecode(folder)), ckpt)
    res = run_process(
        "remove",
        folder,
        "--ckpt",
        ckpt,
        "--out",
        "out",
        "--workers",
        "0",
        "--no-progress",
        cwd=tmp_path,
    )
    assert res.code in (0, 2), res.err[-2000:]
    assert res.code == 0, res.err[-2000:]
    assert os.listdir(_b(tmp_path / "out")) == [b"b.png"]
    keep.check()


def test_evaluate_non_utf8_out(ckpt: Path, overlay_set: Path, tmp_path: Path) -> None:
    """``evaluate --out`` a non-UTF-8 folder: exit 0, results there, no staging folder left."""
    out = _b(tmp_path) + b"/ev" + NON_UTF8
    keep = Untouched(overlay_set, ckpt)
    res = run_process(
        "evaluate",
        "--ckpt",
        ckpt,
        "--overlay-set",
        overlay_set,
        "--out",
        out,
        "--no-spatial-probe",
        "--no-progress",
        cwd=tmp_path,
    )
    assert res.code == 0, res.err[-2000:]
    assert "Traceback" not in res.err
    assert {b"metrics.json", b"report.md", b"grid_box.png"} <= set(os.listdir(out))
    assert [n for n in os.listdir(_b(tmp_path)) if n.startswith(b".")] == []
    keep.check()


def test_overlay_set_non_utf8_out(tmp_path: Path) -> None:
    """``data overlay-set --out`` a non-UTF-8 folder: exit 0, a readable set there."""
    coco = write_coco(tmp_path / "coco")
    out = _b(tmp_path) + b"/set" + NON_UTF8
    keep = Untouched(coco)
    res = run_process(
        *overlay_set_argv(coco, out),
        cwd=tmp_path,
    )
    assert res.code == 0, res.err[-2000:]
    assert set(os.listdir(out)) == {b"clean", b"overlay", b"mask", b"manifest.json"}
    assert [n for n in os.listdir(_b(tmp_path)) if n.startswith(b".")] == []
    keep.check()


def test_preview_non_utf8_out(tmp_path: Path) -> None:
    """``data preview --out`` a non-UTF-8 file name: exit 0, the PNG under those bytes."""
    out = _b(tmp_path) + b"/pv" + NON_UTF8 + b".png"
    res = run_process(
        "data", "preview", "--config", TINY_RECIPE, "--n", "2", "--out", out, cwd=tmp_path
    )
    assert res.code == 0, res.err[-2000:]
    assert os.path.isfile(out)
    assert os.listdir(_b(tmp_path)) == [b"pv" + NON_UTF8 + b".png"]


# -- stale staging folders: the rule ------------------------------------------------------


def _stale(parent: Path, name: str, what: str, pid: int | None) -> Path:
    tag = f"{pid}-" if pid is not None else ""
    folder = parent / f".{name}.{what}-{tag}abcd_123"
    folder.mkdir(parents=True)
    (folder / "half.png").write_bytes(b"half")
    return folder


def _age(path: Path, seconds: float = 3600) -> None:
    t = time.time() - seconds
    for p in [*path.rglob("*"), path]:
        os.utime(p, (t, t), follow_symlinks=False)


@pytest.mark.parametrize("what", ["writing", "partial"])
def test_stale_of_a_dead_process_removed(tmp_path: Path, what: str) -> None:
    """A staging folder of a process that has ended goes; another target's stays."""
    pid = _dead_pid()
    gone = _stale(tmp_path, "out", what, pid)
    other = _stale(tmp_path, "out2", what, pid)
    prefix = _stale(tmp_path, "ou", what, pid)
    assert remove_stale(tmp_path / "out") == [gone.absolute()]
    assert not gone.exists() and other.is_dir() and prefix.is_dir()


@pytest.mark.parametrize("who", ["running", "mine-new", "legacy-new"])
def test_staging_in_use_kept(tmp_path: Path, who: str) -> None:
    """Folders that a running process may be writing are kept."""
    pid = {"running": os.getppid(), "mine-new": os.getpid(), "legacy-new": None}[who]
    folder = _stale(tmp_path, "out", "writing", pid)
    assert remove_stale(tmp_path / "out") == []
    assert folder.is_dir()
    assert sibling(tmp_path / "out", "writing").name.startswith(f".out.writing-{os.getpid()}-")


@pytest.mark.parametrize("who", ["mine-old", "legacy-old"])
def test_stale_older_than_this_process_removed(tmp_path: Path, who: str) -> None:
    """A folder older than this process, with its pid or none (an older blindkit), goes."""
    folder = _stale(tmp_path, "out", "partial", os.getpid() if who == "mine-old" else None)
    _age(folder)
    assert remove_stale(tmp_path / "out") == [folder.absolute()]


def test_stale_old_folder_restores_the_earlier_result(tmp_path: Path) -> None:
    """A swap killed after the old result left: the old result goes back, nothing is lost."""
    pid = _dead_pid()
    old = tmp_path / f".res.old-{pid}-abcd_123"
    (old / "res").mkdir(parents=True)
    (old / "res" / "a.txt").write_text("earlier")
    assert remove_stale(tmp_path / "res") == [old.absolute()]
    assert (tmp_path / "res" / "a.txt").read_text() == "earlier"


@pytest.mark.parametrize("arrived", [False, True])
def test_stale_move_into_settled_in_one_piece(tmp_path: Path, arrived: bool) -> None:
    """``move_into`` killed half-way: the old set back, or the new one finished, never mixed."""
    pid = _dead_pid()
    target = tmp_path / "set"
    target.mkdir()
    (target / "keep.txt").write_text("user")
    old = tmp_path / f".set.old-{pid}-abcd_123"
    new = tmp_path / f".set.writing-{pid}-abcd_123"
    old.mkdir()
    new.mkdir()
    for name in ("a", "manifest"):
        (old / name).write_text("old")
        (new / name).write_text("new")
    if arrived:  # the first new entry was already in
        os.replace(new / "a", target / "a")
    removed = remove_stale(target)
    assert removed == sorted([old.absolute(), new.absolute()])
    want = "new" if arrived else "old"
    assert {p.name: p.read_text() for p in target.iterdir()} == {
        "a": want,
        "manifest": want,
        "keep.txt": "user",
    }


def test_stale_temporary_file_removed(tmp_path: Path) -> None:
    """A single-file write's hidden temporary file of a killed run goes once older."""
    tmp = tmp_path / ".grid.png.ab_12cd3.partial"
    tmp.write_bytes(b"half")
    fresh = tmp_path / ".grid.png.zz_12cd3.partial"
    fresh.write_bytes(b"half")
    _age(tmp)
    assert remove_stale(tmp_path / "grid.png") == [tmp.absolute()]
    assert fresh.exists()


# -- stale staging folders: each command ---------------------------------------------------

NOTE = "staging folder(s) left by an interrupted run"


def _note(err: str, *folders: Path) -> None:
    notes = [ln for ln in err.splitlines() if NOTE in ln]
    assert len(notes) == 1, err[-2000:]
    for f in folders:
        assert f.name in notes[0]


def test_remove_cleans_its_stale_staging(ckpt: Path, tmp_path: Path) -> None:
    """``remove`` removes the dead run's ``.out.partial-*``; ``.other.partial-*`` stays."""
    image = _png(tmp_path / "a.png")
    pid = _dead_pid()
    gone = _stale(tmp_path, "out", "partial", pid)
    other = _stale(tmp_path, "other", "partial", pid)
    keep = Untouched(image, other)
    res = run("remove", image, "--ckpt", ckpt, "--out", "out", "--workers", "0", "--no-progress")
    assert res.code == 0, res.err[-2000:]
    _note(res.err, gone)
    assert not gone.exists() and (tmp_path / "out" / "a.png").is_file()
    keep.check()


def test_evaluate_cleans_its_stale_staging(ckpt: Path, overlay_set: Path, tmp_path: Path) -> None:
    """``evaluate`` removes the dead run's ``.ev.writing-*``; ``.ev2.writing-*`` stays."""
    pid = _dead_pid()
    gone = _stale(tmp_path, "ev", "writing", pid)
    other = _stale(tmp_path, "ev2", "writing", pid)
    keep = Untouched(other, overlay_set)
    res = run(
        "evaluate",
        "--ckpt",
        ckpt,
        "--overlay-set",
        overlay_set,
        "--out",
        "ev",
        "--no-spatial-probe",
        "--no-progress",
    )
    assert res.code == 0, res.err[-2000:]
    _note(res.err, gone)
    assert not gone.exists() and (tmp_path / "ev" / "metrics.json").is_file()
    keep.check()


def test_overlay_set_cleans_its_stale_staging(tmp_path: Path) -> None:
    """``data overlay-set`` removes ``.set.writing-*`` of a dead run before writing."""
    coco = write_coco(tmp_path / "coco")
    pid = _dead_pid()
    gone = _stale(tmp_path, "set", "writing", pid)
    other = _stale(tmp_path, "set2", "writing", pid)
    keep = Untouched(other, coco)
    res = run(
        *overlay_set_argv(coco, "set"),
    )
    assert res.code == 0, res.err[-2000:]
    _note(res.err, gone)
    assert not gone.exists() and (tmp_path / "set" / "manifest.json").is_file()
    keep.check()


def test_preview_cleans_its_stale_temporary_file(tmp_path: Path) -> None:
    """``data preview`` removes the hidden temporary file a killed run left beside ``--out``."""
    gone = tmp_path / ".pv.png.ab_12cd3.partial"
    gone.write_bytes(b"half")
    _age(gone)
    other = tmp_path / ".pv2.png.ab_12cd3.partial"
    other.write_bytes(b"half")
    _age(other)
    keep = Untouched(other)
    res = run("data", "preview", "--config", TINY_RECIPE, "--n", "2", "--out", "pv.png")
    assert res.code == 0, res.err[-2000:]
    _note(res.err, gone)
    assert not gone.exists() and (tmp_path / "pv.png").is_file()
    keep.check()


def test_carpark_cleans_its_stale_staging(tmp_path: Path) -> None:
    """``data carpark`` removes ``OUT/.D1T1.writing-*`` of a dead run (then stops here on a
    camera that does not exist, before rendering)."""
    pid = _dead_pid()
    gone = _stale(tmp_path / "cp", "D1T1", "writing", pid)
    other = _stale(tmp_path / "cp", "D1T2", "writing", pid)
    keep = Untouched(other)
    res = run(
        "data",
        "carpark",
        "--out",
        "cp",
        "--runs",
        "D1T1",
        "--cameras",
        "nosuch",
        "--size",
        "8",
        "--quiet",
    )
    one_line_error(res, "nosuch")
    _note(res.err, gone)
    assert not gone.exists()
    keep.check()
