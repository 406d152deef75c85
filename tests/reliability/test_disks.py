"""Full and read-only disks: one line with the OS's reason, no partial file (issue 29).

``remove``, ``evaluate``, ``data overlay-set`` and ``data preview`` are run over an earlier
output with ``--overwrite`` on a disk that refuses the write. Each must exit 2 with one line
naming the output and the OS's reason (``no space left on device``, ``read-only file
system``, ``permission denied``), leave the earlier output as it was and leave nothing new
(no temporary file, no staging folder).

Three kinds of refusing disk:

- **tmpfs** (``full``, ``readonly``): a real tmpfs of 256 KiB the session mounts itself
  (``mount -t tmpfs``, which needs privileges), filled to the last page or remounted
  read-only. Where mounting is refused these cases are skipped, saying so.
- **patched** (always run): :mod:`blindkit.files`, the layer every file write goes through,
  is patched to raise ``OSError(ENOSPC)`` on ``fsync`` and ``OSError(EROFS)`` / ``EACCES``
  when it creates its temporary file, as a full or read-only disk does.
- **chmod**: a folder of mode ``0o555``; it refuses only a user who is not root, so the case
  is skipped for root.
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from reliability_helpers import (
    TINY_RECIPE,
    Untouched,
    one_line_error,
    overlay_set_argv,
    run,
    smooth,
    write_coco,
)

import blindkit.files
from blindkit.files import shown
from blindkit.images import encode

REASONS = {
    errno.ENOSPC: "no space left on device",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
}


def _png(path: Path, seed: int = 0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(encode(smooth(32, 32, seed), ".png"))
    return path


# -- the disks ----------------------------------------------------------------------------


def _sh(*cmd: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, check=False)


@pytest.fixture(scope="session")
def tmpfs_root(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path | str]:
    """A 256 KiB tmpfs mounted for the session, or why one cannot be mounted here."""
    root = tmp_path_factory.mktemp("tmpfs")
    try:
        res = _sh("mount", "-t", "tmpfs", "-o", "size=256k,mode=0777", "tmpfs", str(root))
    except OSError as exc:
        yield f"no mount command ({exc.strerror})"
        return
    if res.returncode != 0:
        yield f"mount -t tmpfs refused ({res.stderr.strip() or res.returncode})"
        return
    try:
        yield root
    finally:
        _sh("mount", "-o", "remount,rw", str(root))
        _sh("umount", "-l", str(root))


@pytest.fixture
def tmpfs(tmpfs_root: Path | str) -> Iterator[Path]:
    """The session's tmpfs, empty and writable (skipped where none could be mounted)."""
    if isinstance(tmpfs_root, str):
        pytest.skip(f"{tmpfs_root}; the patched variants stand in")
    yield tmpfs_root
    _sh("mount", "-o", "remount,rw", str(tmpfs_root))
    for p in tmpfs_root.iterdir():
        shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()


def _fill(root: Path) -> None:
    """Write ``root/filler`` until the file system has no page left."""
    with open(root / "filler", "wb", buffering=0) as fh:
        chunk = b"\0" * 4096
        try:
            while True:
                fh.write(chunk)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC, exc
    with pytest.raises(OSError):
        (root / "probe").write_bytes(b"\0" * 4096)
    (root / "probe").unlink(missing_ok=True)


class _Patched:
    """``blindkit.files``'s ``os`` and ``tempfile`` with one call raising ``err``."""

    def __init__(self, err: int) -> None:
        self.err = err

    def raising(self, *args: Any, **kwargs: Any) -> Any:
        raise OSError(self.err, os.strerror(self.err))


def _patch(monkeypatch: pytest.MonkeyPatch, err: int) -> None:
    fake = _Patched(err)
    if err == errno.ENOSPC:  # the data does not fit: the write (flushed by fsync) fails
        fake_os = types.SimpleNamespace(**{k: getattr(os, k) for k in dir(os) if k[0] != "_"})
        fake_os.fsync = fake.raising
        monkeypatch.setattr(blindkit.files, "os", fake_os)
    else:  # no file may be made in the folder
        fake_tmp = types.SimpleNamespace(mkstemp=fake.raising)
        monkeypatch.setattr(blindkit.files, "tempfile", fake_tmp)


# -- the commands -------------------------------------------------------------------------

Command = Callable[[Path, Path, Path, Path], tuple[list[Any], Path, Path]]


def _remove(where: Path, work: Path, ckpt: Path, overlay_set: Path) -> tuple[list, Path, Path]:
    image = _png(work / "a.png")
    out = where / "out"
    earlier = _png(out / "a.png", seed=1)
    argv = ["remove", image, "--ckpt", ckpt, "--out", out, "--workers", "0", "--no-progress"]
    return [*argv, "--overwrite"], out, earlier


def _evaluate(where: Path, work: Path, ckpt: Path, overlay_set: Path) -> tuple[list, Path, Path]:
    out = where / "ev"
    out.mkdir()
    (out / "metrics.json").write_text('{"earlier": true}\n')
    argv = ["evaluate", "--ckpt", ckpt, "--overlay-set", overlay_set, "--out", out]
    return [*argv, "--no-spatial-probe", "--no-progress", "--overwrite"], out, out / "metrics.json"


def _overlay_set(where: Path, work: Path, ckpt: Path, overlay_set: Path) -> tuple[list, Path, Path]:
    coco = write_coco(work / "coco")
    out = where / "set"
    out.mkdir()
    (out / "manifest.json").write_text("{}")
    return [*overlay_set_argv(coco, out), "--overwrite"], out, out / "manifest.json"


def _preview(where: Path, work: Path, ckpt: Path, overlay_set: Path) -> tuple[list, Path, Path]:
    earlier = _png(where / "pv.png")
    argv = ["data", "preview", "--config", TINY_RECIPE, "--n", "2", "--out", earlier]
    return [*argv, "--overwrite"], earlier, earlier


COMMANDS: dict[str, Command] = {
    "remove": _remove,
    "evaluate": _evaluate,
    "overlay-set": _overlay_set,
    "preview": _preview,
}


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _refused(res: Any, out: Path, err: int) -> None:
    """One line with the OS's reason, naming ``out`` (or a staging sibling of it)."""
    line = one_line_error(res)
    assert REASONS[err] in line, line
    staging = f"{shown(out.parent)}/.{shown(out.name)}."
    assert shown(out) in line or staging in line, line


def _check(
    command: str,
    err: int,
    where: Path,
    work: Path,
    ckpt: Path,
    overlay_set: Path,
    refuse: Callable[[], None],
) -> None:
    argv, out, earlier = COMMANDS[command](where, work, ckpt, overlay_set)
    refuse()
    keep = Untouched(where, ckpt, overlay_set)
    before = _tree(where)
    res = run(*argv)
    _refused(res, out, err)
    keep.check()
    assert earlier.is_file()
    assert _tree(where) == before  # no partial file, no staging folder


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EROFS, errno.EACCES], ids=REASONS.get)
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_patched_disk_refuses_with_the_os_reason(
    command: str,
    err: int,
    tmp_path: Path,
    ckpt: Path,
    overlay_set: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The file layer patched to fail as a full / read-only disk (runs everywhere)."""
    where = tmp_path / "disk"
    where.mkdir()
    _check(command, err, where, tmp_path, ckpt, overlay_set, lambda: _patch(monkeypatch, err))


TMPFS_CASES = [(c, s) for c in sorted(COMMANDS) for s in ("full", "readonly")]


@pytest.mark.parametrize(("command", "state"), TMPFS_CASES)
def test_tmpfs_refuses_with_the_os_reason(
    command: str, state: str, tmpfs: Path, tmp_path: Path, ckpt: Path, overlay_set: Path
) -> None:
    """A real tmpfs, full to the last page or remounted read-only."""

    def refuse() -> None:
        if state == "full":
            _fill(tmpfs)
        else:
            res = _sh("mount", "-o", "remount,ro", str(tmpfs))
            if res.returncode != 0:
                pytest.skip(f"cannot remount the tmpfs read-only ({res.stderr.strip()})")

    err = errno.ENOSPC if state == "full" else errno.EROFS
    _check(command, err, tmpfs, tmp_path, ckpt, overlay_set, refuse)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_folder_without_write_permission(
    command: str, tmp_path: Path, ckpt: Path, overlay_set: Path
) -> None:
    """A folder of mode 0o555 (refuses only a user who is not root)."""
    if os.geteuid() == 0:
        pytest.skip("root may write into a 0o555 folder; the patched EACCES case stands in")
    where = tmp_path / "disk"
    where.mkdir()
    try:
        _check(
            command, errno.EACCES, where, tmp_path, ckpt, overlay_set, lambda: where.chmod(0o555)
        )
    finally:
        where.chmod(0o755)
