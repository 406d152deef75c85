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
import errno
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from blindkit.errors import BlindkitError

__all__ = [
    "FileError",
    "atomic_writer",
    "check_new",
    "file_error",
    "key_bytes",
    "not_writable",
    "os_reason",
    "read_bytes",
    "shown",
    "shown_text",
    "write_bytes",
    "write_text",
]

PathLike = str | bytes | os.PathLike[str] | os.PathLike[bytes]


class FileError(BlindkitError, OSError):
    """A file cannot be read or written; one line naming it and the OS's reason.

    ``errno`` is the OS error behind it (``None`` for a refusal of blindkit's own, such as an
    existing file without ``--overwrite``), so :func:`os_reason` of a ``FileError`` is the
    OS's reason alone; ``path`` is the file (``None`` when not known).
    """

    path: Path | None = None


def file_error(message: str, cause: OSError, filename: PathLike | None = None) -> FileError:
    """A :class:`FileError` of ``message`` that keeps ``cause``'s errno and a file name."""
    err = FileError(message)
    err.errno = cause.errno  # (``filename`` is not set: OSError would print it instead)
    err.path = Path(os.fsdecode(filename)) if filename is not None else None
    return err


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


def not_writable(folder: PathLike) -> str:
    """Why the existing folder ``folder`` cannot be written, as the OS would say it.

    ``read-only file system`` when it is mounted read-only, else ``permission denied``.
    """
    try:
        if os.statvfs(_path(folder)).f_flag & os.ST_RDONLY:
            return os.strerror(errno.EROFS).lower()
    except OSError:
        pass
    return os.strerror(errno.EACCES).lower()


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
        raise file_error(f"{shown(p)}: cannot read: {os_reason(exc)}", exc, p) from exc


def check_new(path: PathLike, overwrite: bool, option: str = "--overwrite") -> Path:
    """``path`` as a :class:`~pathlib.Path`, refused when it exists and ``overwrite`` is off."""
    p = _path(path)
    if not overwrite and (p.exists() or p.is_symlink()):
        raise FileError(f"{shown(p)}: already exists (pass {option} to replace it)")
    return p


@contextlib.contextmanager
def atomic_writer(
    path: PathLike, overwrite: bool = False, option: str = "--overwrite"
) -> Iterator[BinaryIO]:
    """A binary file that becomes ``path`` only when the block ends without an error.

    The block writes into a hidden temporary file in ``path``'s folder; at its end the file is
    flushed to disk and renamed over ``path`` (``os.replace``, atomic on one file system). On
    any error, in the block or after, the temporary file is removed and an existing ``path``
    is left as it was. Missing parent folders are made.

    Raises:
        FileError: ``path`` exists and ``overwrite`` is off, a parent is a file, or the OS
            refused a step (the message names ``path`` and the OS's reason; ``errno`` is kept).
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
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, p)
        tmp = None
    except FileError:
        raise
    except OSError as exc:
        raise file_error(f"cannot write {shown(p)}: {os_reason(exc)}", exc, p) from exc
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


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
    with atomic_writer(path, overwrite, option) as fh:
        fh.write(data)
    return _path(path)


def write_text(path: PathLike, text: str, overwrite: bool = False) -> Path:
    """:func:`write_bytes` of ``text`` in UTF-8."""
    return write_bytes(path, text.encode("utf-8"), overwrite=overwrite)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def key_bytes(text: str) -> bytes:
    r"""``text`` in UTF-8 for hashing; file-name bytes that are not UTF-8 hash as themselves.

    A key built from a non-UTF-8 file name holds surrogate escapes (``"caf\udce9"``); plain
    ``str.encode`` raises on them. UTF-8 text gives the same bytes (and hashes) as before.
    """
    try:
        return text.encode("utf-8")
    except UnicodeEncodeError:
        try:
            return text.encode("utf-8", "surrogateescape")
        except UnicodeEncodeError:
            return text.encode("utf-8", "surrogatepass")
