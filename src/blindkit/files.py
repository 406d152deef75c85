r"""The one file layer: any name the OS takes, writes that cannot half-happen, OS reasons kept.

Every file blindkit reads or writes goes through here (images through :mod:`blindkit.data.io`
and :mod:`blindkit.images`, which encode and decode in memory and never hand OpenCV a path):

- **Names.** A POSIX file name is bytes; Python shows one that is not valid UTF-8 with
  surrogate escapes (``b"a\xff"`` is ``"a\udcff"``), which ``open`` takes but OpenCV does not
  (it crashes) and a UTF-8 terminal cannot print. :func:`shown` is the printable form used in
  every message (``a\xff``).
- **Writes.** :func:`write_bytes` writes to a hidden temporary file in the same folder, flushes
  it to disk and renames it over the target (an atomic ``os.replace``): a full disk or a kill
  leaves the old file, or none, never half of one. ``overwrite=False`` refuses an existing file.
- **Reasons.** Every failure is a :class:`FileError` line naming the file and the OS's reason
  (``no space left on device``, ``read-only file system``, ``permission denied``).

Example:
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> _ = write_bytes(p, b"one")
    >>> write_bytes(p, b"two")
    Traceback (most recent call last):
    ...
    blindkit.files.FileError: ...a.txt: already exists (pass --overwrite to replace it)
    >>> shown(b"bad\xffname")
    'bad\\xffname'
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from blindkit.errors import BlindkitError

__all__ = [
    "FileError",
    "check_new",
    "os_reason",
    "read_bytes",
    "shown",
    "shown_text",
    "write_bytes",
    "write_text",
]

PathLike = str | bytes | os.PathLike[str] | os.PathLike[bytes]


class FileError(BlindkitError, OSError):
    """A file cannot be read or written; one line naming it and the OS's reason."""


def shown_text(text: str) -> str:
    r"""``text`` with undecodable file-name bytes as ``\xNN`` (safe to print on any terminal)."""
    try:
        raw = text.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:  # a lone surrogate that is not an escaped byte
        return text.encode("utf-8", "backslashreplace").decode("utf-8")
    return raw.decode("utf-8", "backslashreplace")


def shown(path: PathLike) -> str:
    r"""The printable form of a file name: bytes that are not UTF-8 are shown as ``\xNN``."""
    name = os.fsdecode(path) if isinstance(path, bytes | str) else os.fsdecode(os.fspath(path))
    return shown_text(name)


def os_reason(exc: BaseException) -> str:
    """The OS's reason for ``exc``, lower-case (``no space left on device``), or its text."""
    if isinstance(exc, OSError) and exc.errno is not None:
        return os.strerror(exc.errno).lower()
    if isinstance(exc, OSError) and exc.strerror:
        return str(exc.strerror).lower()
    return shown_text(str(exc)) or type(exc).__name__


def _path(path: PathLike) -> Path:
    return Path(os.fsdecode(path))


def read_bytes(path: PathLike, what: str = "file") -> bytes:
    """The bytes of ``path``; :class:`FileError` naming it (and the reason) when it cannot.

    Args:
        path: any name the OS takes, str or bytes.
        what: what the file is, for the message (``image``, ``recipe``).
    """
    p = _path(path)
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise FileError(f"{shown(p)}: {what} not found") from None
    except IsADirectoryError:
        raise FileError(f"{shown(p)}: is a folder, not a {what}") from None
    except OSError as exc:
        raise FileError(f"{shown(p)}: cannot read: {os_reason(exc)}") from exc


def check_new(path: PathLike, overwrite: bool, option: str = "--overwrite") -> Path:
    """``path`` as a :class:`~pathlib.Path`, refused when it exists and ``overwrite`` is off."""
    p = _path(path)
    if not overwrite and (p.exists() or p.is_symlink()):
        raise FileError(f"{shown(p)}: already exists (pass {option} to replace it)")
    return p


def write_bytes(
    path: PathLike, data: bytes, overwrite: bool = False, option: str = "--overwrite"
) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file + rename); returns the path.

    Missing parent folders are made. The file is never seen half-written: on any error (a full
    disk, a read-only file system) the temporary file is removed and an existing ``path`` is
    left as it was.

    Args:
        path: the file, any name the OS takes.
        data: its new content.
        overwrite: replace an existing file (otherwise :class:`FileError`).
        option: the flag named in the refusal.

    Raises:
        FileError: ``path`` exists and ``overwrite`` is off, or it cannot be written (the
            message names it and the OS's reason).
    """
    p = check_new(path, overwrite, option)
    if p.is_dir():
        raise FileError(f"{shown(p)}: is a folder, cannot write a file there")
    blocker = next((a for a in p.parents if a.exists() or a.is_symlink()), None)
    if blocker is not None and not blocker.is_dir():
        raise FileError(f"cannot write {shown(p)}: {shown(blocker)} is a file, not a folder")
    tmp: str | None = None
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".partial", dir=p.parent)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, p)
        tmp = None
    except OSError as exc:
        raise FileError(f"cannot write {shown(p)}: {os_reason(exc)}") from exc
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    return p


def write_text(path: PathLike, text: str, overwrite: bool = False) -> Path:
    """:func:`write_bytes` of ``text`` in UTF-8."""
    return write_bytes(path, text.encode("utf-8"), overwrite=overwrite)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
