"""Staged writes (``blindkit.outputs``): results get ordinary permissions, and the last name
moved in (a manifest) is the first out and the last in."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from blindkit import outputs
from blindkit.outputs import move_into, sibling, staged


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_a_staged_result_is_not_left_private(tmp_path: Path) -> None:
    # mkdtemp makes 0700 folders; a result renamed into place must not keep that mode.
    with staged(tmp_path / "result") as tmp:
        (tmp / "a.txt").write_text("x")
    assert stat.S_IMODE((tmp_path / "result").stat().st_mode) == 0o777 & ~_umask()
    assert stat.S_IMODE(sibling(tmp_path / "x", "w").stat().st_mode) == 0o777 & ~_umask()


def test_move_into_takes_the_last_name_out_first_and_in_last(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target, new = tmp_path / "set", tmp_path / "new"
    for root in (target, new):
        (root / "clean").mkdir(parents=True)
        (root / "manifest.json").write_text(root.name)
    (target / "keep.txt").write_text("kept")
    moves: list[tuple[str, str]] = []
    real = os.replace

    def record(src: os.PathLike[str], dst: os.PathLike[str]) -> None:
        moves.append((Path(src).parent.name, Path(src).name))
        real(src, dst)

    monkeypatch.setattr(outputs.os, "replace", record)
    move_into(new, target, ("clean", "manifest.json"))
    assert [name for _, name in moves] == ["manifest.json", "clean", "clean", "manifest.json"]
    assert moves[0][0] == "set" and moves[-1][0] == "new"
    assert (target / "manifest.json").read_text() == "new"
    assert (target / "keep.txt").read_text() == "kept"
