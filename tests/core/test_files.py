"""The one file layer (issue 29): any name the OS takes, atomic writes, the OS's reasons kept."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from blindkit import files
from blindkit.files import FileError, read_bytes, shown, shown_text, write_bytes

BAD = os.fsdecode(b"caf\xe9-\xff")  # not UTF-8: surrogate-escaped, as os.listdir gives it


def test_names_that_are_not_utf8_are_shown_escaped() -> None:
    assert shown(b"/a/caf\xe9") == "/a/caf\\xe9"
    assert shown(Path("/a") / BAD) == "/a/caf\\xe9-\\xff"
    assert shown_text(f"x {BAD} y") == "x caf\\xe9-\\xff y"
    assert shown_text("\ud800 lone") == "\\ud800 lone"  # not an escaped byte: still printable
    shown_text(f"x {BAD}").encode("utf-8")  # never raises on a UTF-8 terminal


@pytest.mark.parametrize("name", [BAD, os.fsencode(BAD)], ids=["str", "bytes"])
def test_write_and_read_any_name(tmp_path: Path, name: str | bytes) -> None:
    target = (
        os.path.join(os.fsencode(tmp_path), name) if isinstance(name, bytes) else tmp_path / name
    )
    write_bytes(target, b"data")
    assert read_bytes(target) == b"data"
    assert os.fsencode(BAD) in os.listdir(os.fsencode(tmp_path))


def test_an_existing_file_is_kept_without_overwrite(tmp_path: Path) -> None:
    p = tmp_path / "a.bin"
    write_bytes(p, b"one")
    with pytest.raises(FileError, match=r"a\.bin: already exists \(pass --force to replace it\)"):
        write_bytes(p, b"two", option="--force")
    assert p.read_bytes() == b"one"
    write_bytes(p, b"two", overwrite=True)
    assert p.read_bytes() == b"two"


@pytest.mark.parametrize(
    ("where", "code", "reason"),
    [
        ("write", errno.ENOSPC, "no space left on device"),
        ("fsync", errno.ENOSPC, "no space left on device"),
        ("replace", errno.EROFS, "read-only file system"),
        ("mkstemp", errno.EACCES, "permission denied"),
    ],
)
def test_a_failed_write_keeps_the_old_file_and_no_temporary(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, where: str, code: int, reason: str
) -> None:
    p = tmp_path / "model.bin"
    p.write_bytes(b"good")

    def fail(*args: object, **kwargs: object) -> None:
        raise OSError(code, os.strerror(code))

    if where == "write":
        real_fdopen = os.fdopen

        class Full:
            def __init__(self, fd: int, mode: str) -> None:
                self.fh = real_fdopen(fd, mode)

            def __enter__(self) -> Full:
                return self

            def __exit__(self, *exc: object) -> None:
                self.fh.close()

            def write(self, data: bytes) -> int:
                self.fh.write(data[:2])
                raise OSError(code, os.strerror(code))

        monkeypatch.setattr(files.os, "fdopen", Full)
    elif where == "mkstemp":
        monkeypatch.setattr(files.tempfile, "mkstemp", fail)
    else:
        monkeypatch.setattr(files.os, where, fail)
    with pytest.raises(FileError) as err:
        write_bytes(p, b"new content", overwrite=True)
    assert str(err.value) == f"cannot write {p}: {reason}"
    assert p.read_bytes() == b"good"
    assert sorted(q.name for q in tmp_path.iterdir()) == ["model.bin"]


def test_a_parent_that_is_a_file_is_named(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    with pytest.raises(FileError, match=r"cannot write .*f/out\.png: .*/f is a file, not a folder"):
        write_bytes(tmp_path / "f" / "out.png", b"x")


def test_reading_names_the_file_and_why(tmp_path: Path) -> None:
    with pytest.raises(FileError, match=r"caf\\xe9-\\xff\.png: image not found"):
        read_bytes(tmp_path / (BAD + ".png"), what="image")
    with pytest.raises(FileError, match="is a folder, not a recipe"):
        read_bytes(tmp_path, what="recipe")


def test_written_files_have_ordinary_permissions(tmp_path: Path) -> None:
    p = write_bytes(tmp_path / "a.txt", b"x")
    mask = os.umask(0)
    os.umask(mask)
    assert p.stat().st_mode & 0o777 == 0o666 & ~mask


def test_stdout_of_the_command_line_prints_any_name() -> None:
    """A strict UTF-8 stdout would raise on a non-UTF-8 name; the CLI makes it escape instead."""
    import subprocess
    import sys

    code = (
        "import os; from blindkit.cli import _printable_streams; "
        "_printable_streams(); print(os.fsdecode(b'caf\\xe9'))"
    )
    env = {**os.environ, "PYTHONIOENCODING": "utf-8:strict"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, env=env, check=False)
    assert proc.returncode == 0, proc.stderr.decode()
    assert proc.stdout == b"caf\\udce9\n"
