"""Writing results so that an interruption never leaves half of them.

Commands that write folders (``evaluate --out``, ``data carpark``) write into a hidden
sibling folder first (same file system, so renames are atomic) and move the result into place
only when it is complete: a run stopped half-way leaves the old result as it was.

Example:
    >>> import tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> with staged(root / "result") as tmp:
    ...     _ = (tmp / "a.txt").write_text("done")
    >>> (root / "result" / "a.txt").read_text()
    'done'
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

__all__ = ["existing_outputs", "move_into", "sibling", "staged"]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def sibling(path: Path, what: str) -> Path:
    """A new hidden folder beside ``path`` (``.NAME.WHAT-xxxx``), creating the parents.

    It gets the permissions of an ordinary new folder (``mkdtemp`` makes it private), since a
    staged folder may be renamed into place as the result itself.

    Raises:
        OSError: the parent folder cannot be made or written.
    """
    parent = path.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.absolute().name}.{what}-", dir=parent))
    os.chmod(tmp, 0o777 & ~_umask())
    return tmp


def _replace_folder(new: Path, target: Path) -> None:
    """Put the folder ``new`` at ``target``; an existing ``target`` is removed only after."""
    if not target.exists():
        os.replace(new, target)
        return
    old = sibling(target, "old")
    try:
        os.replace(target, old / target.name)
        os.replace(new, target)
    finally:
        shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def staged(target: str | os.PathLike[str]) -> Iterator[Path]:
    """Write a whole folder in a sibling, then rename it to ``target`` (replacing it).

    If the body raises (or is interrupted), the sibling is removed and ``target`` is untouched.
    """
    path = Path(target)
    tmp = sibling(path, "writing")
    try:
        yield tmp
        _replace_folder(tmp, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def move_into(new: Path, target: Path, names: Sequence[str]) -> None:
    """Move the files (or folders) ``names`` of the complete folder ``new`` into ``target``.

    Files of ``target`` not in ``names`` are kept; the old ``names`` go only after every new
    file is in ``target``'s file system, so the window left for an interruption is a few
    renames. The old entries leave in reverse order and the new ones arrive in order, so the
    last name (a manifest, say) is the first to go and the last to come: a folder caught
    half-way never shows it beside incomplete files.
    """
    target.mkdir(parents=True, exist_ok=True)
    old = sibling(target, "old")
    try:
        for name in reversed(names):
            if (target / name).exists():
                os.replace(target / name, old / name)
        for name in names:
            os.replace(new / name, target / name)
    finally:
        shutil.rmtree(old, ignore_errors=True)


def existing_outputs(folder: str | os.PathLike[str], patterns: Sequence[str]) -> list[Path]:
    """Files in ``folder`` matching any of the glob ``patterns`` (sorted)."""
    root = Path(folder)
    if not root.is_dir():
        return []
    return sorted({p for pattern in patterns for p in root.glob(pattern)})
