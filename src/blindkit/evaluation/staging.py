"""Write a folder's new files beside it first, and move them into place only when all are done.

:class:`StagedFolder` gives paths in a sibling temporary folder
(``.<name>.partial-PID-XXXX`` next to the target; inside the target when only the target is
writable). On success, :meth:`StagedFolder.commit`
renames the temporary folder to the target when the target does not exist yet, or moves
each new file into the target with :func:`os.replace` (an atomic rename on one file system)
when it does, so files of the target that are not rewritten are kept. On any error, or
an interruption (Ctrl-C), the temporary folder is deleted and the target is untouched: an
old result is never left half replaced by a run that did not finish.

Example:
    >>> import tempfile
    >>> root = Path(tempfile.mkdtemp())
    >>> with StagedFolder(root / "out") as staged:
    ...     _ = staged.path("a.txt").write_text("new")
    >>> sorted(p.name for p in (root / "out").iterdir())
    ['a.txt']
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from types import TracebackType

from blindkit.files import FileError, os_reason, shown
from blindkit.outputs import sibling

__all__ = ["StagedFolder"]


class StagedFolder:
    """A target folder whose new files are written to a sibling temporary folder first.

    Args:
        target: the folder the files end up in (created with its parents if missing).

    Use as a context manager: leaving the block normally commits, leaving it by an exception
    (``KeyboardInterrupt`` included) discards the temporary folder.
    """

    def __init__(self, target: str | Path) -> None:
        self.target = Path(target)
        self._tmp: Path | None = None
        self._names: list[str] = []

    @property
    def tmp(self) -> Path:
        """The temporary folder (exists between ``__enter__`` and commit or discard)."""
        if self._tmp is None:
            raise RuntimeError("StagedFolder is not open; use it in a with block")
        return self._tmp

    def __enter__(self) -> StagedFolder:
        try:
            try:
                self._tmp = sibling(self.target, "partial")
            except PermissionError:
                if not self.target.is_dir():
                    raise
                # A writable target under a read-only folder: stage inside it (same file system).
                self._tmp = sibling(self.target / self.target.name, "partial")
        except OSError as exc:
            raise FileError(f"cannot write into {shown(self.target)}: {os_reason(exc)}") from exc
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()

    def path(self, name: str) -> Path:
        """Where to write the file that becomes ``target/name`` (a plain file name)."""
        if Path(name).name != name or name in ("", ".", ".."):
            raise ValueError(f"StagedFolder.path takes a plain file name, got {name!r}")
        self._names.append(name)
        return self.tmp / name

    def commit(self) -> list[Path]:
        """Move the new files into the target; returns their final paths.

        Raises:
            FileError: the OS refused a rename (the message names the target and the reason);
                the files already moved are complete, the others are discarded.
        """
        try:
            return self._commit()
        except FileError:
            raise
        except OSError as exc:
            raise FileError(
                f"cannot move results into {shown(self.target)}: {os_reason(exc)}"
            ) from exc

    def _commit(self) -> list[Path]:
        tmp = self.tmp
        finals = [self.target / n for n in self._names if (tmp / n).exists()]
        try:
            if not self.target.exists():
                try:
                    os.rename(tmp, self.target)  # the whole folder appears at once
                    self._tmp = None
                    return finals
                except OSError:  # created meanwhile: fall back to file by file
                    pass
            self.target.mkdir(parents=True, exist_ok=True)
            for name in self._names:  # files: each os.replace is atomic, no old copy needed
                if (tmp / name).exists():
                    os.replace(tmp / name, self.target / name)
        finally:
            self.discard()
        return finals

    def discard(self) -> None:
        """Delete the temporary folder and what is in it (the target is not touched)."""
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None
