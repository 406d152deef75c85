"""Helpers of the bad-input suite: run a command in-process, judge its error, hash inputs.

:func:`run` returns what a user would see (exit status, stdout, stderr);
:func:`one_line_error` is the verdict the suite asks of every bad input; :class:`Untouched`
proves that no input file changed.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from blindkit.cli import main
from blindkit.files import shown

TINY_RECIPE = "experiments/tiny_blind"


@dataclass
class Result:
    """What one command showed: exit status, stdout and stderr."""

    code: int
    out: str
    err: str


def run(*argv: str | os.PathLike[str]) -> Result:
    """Run ``blindkit ARGV`` in-process; a ``SystemExit`` is read as the exit status."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([os.fspath(a) for a in argv])
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    return Result(int(code), out.getvalue(), err.getvalue())


#: The hint only the last-resort guard of ``blindkit.cli.main`` prints: an error nobody foresaw.
GUARD_HINT = "shows the traceback)"


def one_line_error(result: Result, *names: str | os.PathLike[str], guard: bool = False) -> str:
    """Assert a one-line error (status 2, no traceback) naming each of ``names``; return it.

    Names are compared in their printable form (:func:`blindkit.files.shown`), so a file name
    that is not UTF-8 is looked for as ``\\xNN``. Unless ``guard``, the line must not come
    from the last-resort guard (an error blindkit did not foresee).
    """
    text = result.err
    assert "Traceback" not in text, text
    errors = [ln for ln in text.splitlines() if "error:" in ln]
    assert result.code == 2, (result.code, text[-2000:])
    assert len(errors) == 1, text[-2000:]
    if not guard:
        assert GUARD_HINT not in errors[0], f"last-resort guard: {errors[0]}"
    for name in names:
        want = shown(name) if isinstance(name, bytes) else shown(os.fspath(name))
        assert want in errors[0], (want, errors[0])
    return errors[0]


def run_process(
    *argv: str | bytes | os.PathLike[str] | os.PathLike[bytes],
    cwd: str | os.PathLike[str] | None = None,
    timeout: float = 300,
    env: dict[str, str] | None = None,
) -> Result:
    """Run ``python -m blindkit ARGV`` in a subprocess (arguments may be bytes).

    A death by signal (a segfault, say) fails the calling test at once, with what the process
    printed: no command may ever end that way.
    """
    cmd: list[str | bytes] = [sys.executable, "-m", "blindkit"]
    cmd += [a if isinstance(a, bytes | str) else os.fspath(a) for a in argv]
    full_env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONIOENCODING": "utf-8", **(env or {})}
    proc = subprocess.run(
        cmd, cwd=cwd, capture_output=True, timeout=timeout, env=full_env, check=False
    )
    out = proc.stdout.decode("utf-8", "backslashreplace")
    err = proc.stderr.decode("utf-8", "backslashreplace")
    assert proc.returncode >= 0, f"killed by signal {-proc.returncode}: {err[-2000:]}"
    return Result(proc.returncode, out, err)


#: A file-name part that is not valid UTF-8 (any POSIX file system takes it).
NON_UTF8 = b"caf\xe9-\xff"


def non_utf8(folder: Path, stem: str, suffix: str = "") -> Path:
    """``folder / (stem + NON_UTF8 + suffix)`` as a Path (surrogate-escaped, as ``os`` gives it)."""
    return folder / os.fsdecode(stem.encode() + NON_UTF8 + suffix.encode())


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class Untouched:
    """Hashes of every file under some paths, compared on :meth:`check`."""

    def __init__(self, *paths: str | os.PathLike[str]) -> None:
        self.paths = [Path(p) for p in paths]
        self.before = self._hashes()

    def _hashes(self) -> dict[str, str]:
        out: dict[str, str] = {}
        for p in self.paths:
            files = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file())
            for f in files:
                out[str(f)] = _digest(f)
        return out

    def check(self) -> None:
        """Assert that the same files exist with the same content."""
        assert self._hashes() == self.before


@contextlib.contextmanager
def chdir(path: Path) -> Iterator[None]:
    """Work in ``path`` (LightningCLI writes ``config.yaml`` into the working folder)."""
    saved = Path.cwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(saved)


def smooth(h: int = 32, w: int = 32, seed: int = 0) -> np.ndarray:
    """A smooth uint8 BGR gradient."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    img = rng.uniform(40, 200, 3) + xx[..., None] * rng.uniform(-1, 1, 3) + yy[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def write_coco(root: Path, n: int = 12) -> Path:
    """``root/images/*.png`` and ``root/ann.json``: a red car on every other 48x48 image."""
    (root / "images").mkdir(parents=True)
    images, anns = [], []
    for i in range(n):
        img = smooth(48, 48, i)
        name = f"{i:04d}.png"
        if i % 2 == 0:
            cv2.rectangle(img, (8, 8), (30, 26), (0, 0, 255), -1)
            poly = [8, 8, 30, 8, 30, 26, 8, 26]
            anns.append(
                {
                    "id": 100 + i,
                    "image_id": i,
                    "category_id": 3,
                    "iscrowd": 0,
                    "segmentation": [poly],
                    "area": 396.0,
                    "bbox": [8, 8, 22, 18],
                }
            )
        cv2.imwrite(str(root / "images" / name), img)
        images.append({"id": i, "file_name": name, "height": 48, "width": 48})
    cats = [{"id": 3, "name": "car", "supercategory": "vehicle"}]
    ann = root / "ann.json"
    ann.write_text(json.dumps({"images": images, "annotations": anns, "categories": cats}))
    return root


def overlay_set_argv(coco: Path, out: str | bytes | os.PathLike[str]) -> list:
    """``data overlay-set`` of two 32 px samples from the COCO folder ``coco`` into ``out``."""
    return [
        *("data", "overlay-set", "--annotations", coco / "ann.json", "--images", coco / "images"),
        *("--classes", "car", "--n", "2", "--size", "32", "--held-out-fraction", "0.5"),
        *("--min-area", "16", "--out", out, "--no-progress"),
    ]


def coco_recipe(root: Path, path: Path, size: int = 32, extra: str = "") -> Path:
    """A recipe whose data is the COCO folder ``root`` (car blind, held-out half)."""
    path.write_text(
        "blindkit_recipe: 1\n"
        "data:\n"
        "  class_path: blind-pairs\n"
        "  init_args:\n"
        "    sources:\n"
        "      - class_path: coco\n"
        f"        init_args: {{annotation_file: {root / 'ann.json'}, image_dir: {root / 'images'},"
        " min_area: 16}\n"
        "    class_set: {class_path: classes, init_args: {names: [car]}}\n"
        f"    image_size: {size}\n"
        "    batch_size: 2\n"
        "    held_out: {class_path: blindkit.data.source.HeldOutSplit, init_args: {fraction: 0.5}}\n"
        f"{extra}"
    )
    return path
