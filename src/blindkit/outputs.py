"""Writing results so that an interruption never leaves half of them, nor its leftovers.

Commands that write folders (``evaluate --out``, ``data carpark``, ``remove``) write into a
hidden sibling folder first (same file system, so renames are atomic) and move the result into
place only when it is complete: a run stopped half-way leaves the old result as it was.

**Staging folders and the stale ones.** A sibling is named ``.NAME.WHAT-PID-xxxxxxxx``
(``WHAT`` is ``writing``, ``partial`` or ``old``; ``PID`` the process writing it). A run that
is killed (``SIGKILL``, a power cut) cannot remove its own; :func:`remove_stale`, called by the
next run of a command for the same target, removes those of that target only (another
target's are kept) and only when no running process can be using them:

- a folder carrying a PID is stale when no process with that PID runs on this machine (or
  the PID is this process's own but the folder is older than this process);
- a folder without a PID (written by an older blindkit) is stale when it was last changed
  before this process started.

The hidden temporary file of a single-file write (``.NAME.xxxxxxxx.partial``, from
:func:`blindkit.files.write_bytes`) is stale when it was last changed before this process
started. A stale ``old`` folder holds an earlier result that was being replaced: each entry of it whose
name is missing from the target is moved back first, so nothing is lost. The rule assumes one
machine's process ids (a staging folder on a file system shared by several machines while
both run is not told apart).

Example:
    >>> import tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> with staged(root / "result") as tmp:
    ...     _ = (tmp / "a.txt").write_text("done")
    >>> (root / "result" / "a.txt").read_text()
    'done'
    >>> remove_stale(root / "result")
    []
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import stat
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

from blindkit.files import shown

__all__ = [
    "STAGING_KINDS",
    "clean_stale",
    "existing_outputs",
    "move_into",
    "remove_stale",
    "sibling",
    "staged",
]

#: The ``WHAT`` of staging folders (``.NAME.WHAT-PID-xxxxxxxx``).
STAGING_KINDS = ("writing", "partial", "old")

#: When this process started (seconds since the epoch); no staging folder of it is older.
_STARTED = time.time()


def _process_start() -> float:
    """This process's start time (from ``/proc`` where there is one), else module import."""
    try:
        with open("/proc/self/stat", "rb") as fh:
            ticks = int(fh.read().rsplit(b")", 1)[1].split()[19])
        with open("/proc/stat", "rb") as fh:
            boot = next(int(ln.split()[1]) for ln in fh if ln.startswith(b"btime "))
        return min(_STARTED, boot + ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError, StopIteration):
        return _STARTED


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def sibling(path: Path, what: str) -> Path:
    """A new hidden folder beside ``path`` (``.NAME.WHAT-PID-xxxx``), creating the parents.

    It gets the permissions of an ordinary new folder (``mkdtemp`` makes it private), since a
    staged folder may be renamed into place as the result itself.

    Raises:
        OSError: the parent folder cannot be made or written.
    """
    parent = path.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    prefix = f".{path.absolute().name}.{what}-{os.getpid()}-"
    tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))
    os.chmod(tmp, 0o777 & ~_umask())
    return tmp


def _running(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    except OSError:
        return True
    return True


def _last_change(folder: Path) -> float:
    """The latest modification time of ``folder`` and its direct entries."""
    times = [folder.lstat().st_mtime]
    with contextlib.suppress(OSError):
        times += [p.lstat().st_mtime for p in folder.iterdir()]
    return max(times)


def _is_stale(folder: Path, pid: int | None, started: float) -> bool:
    try:
        if not folder.is_dir() or folder.is_symlink():
            return False
        older = _last_change(folder) < started
    except OSError:
        return False
    if pid is None:
        return older
    if pid == os.getpid():
        return older
    return not _running(pid)


def _stale_file(entry: Path, started: float) -> bool:
    try:
        st = entry.lstat()
    except OSError:
        return False
    return stat.S_ISREG(st.st_mode) and st.st_mtime < started


def _restore(old: Path, target: Path, new: Path | None) -> None:
    """Put ``target`` back in one piece from the stale ``old`` folder of an interrupted swap.

    ``_replace_folder`` leaves the whole earlier target as ``old/NAME``: it goes back when
    ``target`` is missing. :func:`move_into` leaves the replaced entries in ``old`` and the
    complete new ones in ``new`` (the run's ``writing`` folder): stopped before any new entry
    arrived, the old ones go back; stopped half-way, the swap is finished from ``new``. Either
    way the target never mixes an earlier and a later result.
    """
    entries = sorted(old.iterdir())
    if [e.name for e in entries] == [target.name]:
        if not target.exists() and not target.is_symlink():
            os.replace(entries[0], target)
        return
    target.mkdir(parents=True, exist_ok=True)
    arrived = [e for e in entries if (target / e.name).exists() or (target / e.name).is_symlink()]
    source = new if arrived and new is not None else old
    for entry in sorted(source.iterdir()):
        dest = target / entry.name
        if not dest.exists() and not dest.is_symlink():
            os.replace(entry, dest)


def remove_stale(target: str | os.PathLike[str]) -> list[Path]:
    """Remove the stale staging folders of ``target`` (the rule is in the module doc).

    Only siblings named for ``target`` itself are looked at; a stale ``old`` folder is first
    restored into ``target`` (its missing entries moved back). Folders that cannot be removed
    are left (and not returned).

    Returns:
        The folders removed, sorted.
    """
    path = Path(os.fspath(target)).absolute()
    parent = path.parent
    if not parent.is_dir():
        return []
    kinds = "|".join(STAGING_KINDS)
    pattern = re.compile(
        rf"\.{re.escape(path.name)}\.(?P<what>{kinds})-(?:(?P<pid>\d+)-)?[a-z0-9_]{{8}}",
        re.DOTALL,
    )
    temp_file = re.compile(rf"\.{re.escape(path.name)}\.[a-z0-9_]{{8}}\.partial", re.DOTALL)
    started = _process_start()
    found: list[tuple[Path, str, int | None]] = []
    try:
        entries = sorted(parent.iterdir())
    except OSError:
        return []
    for entry in entries:
        if temp_file.fullmatch(entry.name) and _stale_file(entry, started):
            found.append((entry, "file", None))
        match = pattern.fullmatch(entry.name)
        if match is not None:
            pid = int(match["pid"]) if match["pid"] else None
            if _is_stale(entry, pid, started):
                found.append((entry, match["what"], pid))
    # ``old`` first: an interrupted swap is settled while its ``writing`` folder is there.
    found.sort(key=lambda f: (f[1] != "old", f[0]))
    removed: list[Path] = []
    for entry, what, pid in found:
        try:
            if what == "old":
                new = next((f[0] for f in found if f[1] == "writing" and f[2] == pid), None)
                _restore(entry, path, new if pid is not None else None)
            if what == "file":
                entry.unlink()
            else:
                shutil.rmtree(entry)
        except OSError:
            continue
        removed.append(entry)
    return sorted(removed)


def clean_stale(prog: str, *targets: str | os.PathLike[str]) -> list[Path]:
    """:func:`remove_stale` of each target, and one note on stderr naming what went.

    Args:
        prog: the command, for the note (``blindkit remove``).
        targets: the files or folders the command is about to write.

    Returns:
        The staging folders (and temporary files) removed.
    """
    removed = [p for t in targets for p in remove_stale(t)]
    if removed:
        names = ", ".join(shown(p) for p in removed)
        print(
            f"{prog}: note: removed {len(removed)} staging folder(s) left by an interrupted "
            f"run: {names}",
            file=sys.stderr,
        )
    return removed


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
