"""Training runs lose nothing (issue 29): atomic checkpoints, full and read-only disks during
``fit``, resume to new limits, ``enable_checkpointing false`` honoured, a folder per run.

Full and read-only disks are real tmpfs mounts where this process may mount (probed once per
session); where it may not, those cases are skipped and the same failures are produced by
patching the I/O (``torch.save`` / ``os.fsync`` / ``os.replace`` / ``tempfile.mkstemp`` raising
``ENOSPC`` or ``EROFS``), which runs everywhere.
"""

from __future__ import annotations

import errno
import os
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import torch
from reliability_helpers import TINY_RECIPE, Untouched, one_line_error, run

from blindkit import engine
from blindkit.files import FileError
from blindkit.tasks.atomic_checkpoint import AtomicCheckpointIO, install_atomic_checkpoint_io

# 16 training images in batches of 8: 2 steps an epoch; omega's schedule off, so a resumed
# run and a fresh one must end on the same weights bit for bit.
TINY = [
    "--config",
    TINY_RECIPE,
    "--data.init_args.train_length",
    "16",
    "--model.init_args.omega_warmup",
    "0",
    "--model.init_args.omega_ramp",
    "0",
]


def fit(root: Path, *args: str | os.PathLike[str]) -> Any:
    """``blindkit fit`` of the tiny recipe into ``root`` (in-process)."""
    return run("fit", *TINY, "--trainer.default_root_dir", root, *args)


def _ckpt(path: Path) -> dict[str, Any]:
    return torch.load(path, weights_only=True)


def _no_partial(root: Path) -> None:
    left = [p for p in root.rglob("*") if p.name.endswith(".partial")]
    assert not left, left


# ---------------------------------------------------------------- the plugin, alone
def _fail(exc_errno: int) -> Any:
    def raiser(*args: Any, **kwargs: Any) -> Any:
        raise OSError(exc_errno, os.strerror(exc_errno))

    return raiser


def _half_save(exc_errno: int) -> Any:
    def save(obj: Any, f: Any, *args: Any, **kwargs: Any) -> None:
        f.write(b"PK\x03\x04 half a checkpoint")
        raise OSError(exc_errno, os.strerror(exc_errno))

    return save


def _torch_style(exc_errno: int) -> Any:
    """As ``torch.save`` fails on a full disk: a RuntimeError raised while the OSError is handled."""

    def save(obj: Any, f: Any, *args: Any, **kwargs: Any) -> None:
        f.write(b"PK\x03\x04")
        try:
            raise OSError(exc_errno, os.strerror(exc_errno))
        except OSError:
            raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos")  # noqa: B904

    return save


FAILURES = {
    "torch-ENOSPC": (torch, "save", _torch_style(errno.ENOSPC), "no space left on device"),
    "write-ENOSPC": (torch, "save", _half_save(errno.ENOSPC), "no space left on device"),
    "write-EROFS": (torch, "save", _half_save(errno.EROFS), "read-only file system"),
    "fsync-ENOSPC": (os, "fsync", _fail(errno.ENOSPC), "no space left on device"),
    "replace-ENOSPC": (os, "replace", _fail(errno.ENOSPC), "no space left on device"),
    "replace-EROFS": (os, "replace", _fail(errno.EROFS), "read-only file system"),
    "mkstemp-EROFS": (tempfile, "mkstemp", _fail(errno.EROFS), "read-only file system"),
}


@pytest.mark.parametrize("previous", [True, False], ids=["previous-kept", "no-previous"])
@pytest.mark.parametrize("failure", list(FAILURES))
def test_a_failed_save_keeps_the_previous_checkpoint_and_leaves_no_temp_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, failure: str, previous: bool
) -> None:
    """ENOSPC/EROFS at each step of a save (patched I/O): one line, the old file intact."""
    target = tmp_path / "ckpts" / "last.ckpt"
    io = AtomicCheckpointIO()
    if previous:
        io.save_checkpoint({"global_step": 4, "w": torch.ones(3)}, target)
    before = Untouched(tmp_path)
    module, name, fake, reason = FAILURES[failure]
    monkeypatch.setattr(module, name, fake)
    with pytest.raises(FileError) as caught:
        io.save_checkpoint({"global_step": 8, "w": torch.zeros(3)}, target)
    monkeypatch.undo()
    assert str(caught.value) == f"cannot write {target}: {reason}"
    assert "\n" not in str(caught.value)
    before.check()
    _no_partial(tmp_path)
    if previous:
        assert _ckpt(target)["global_step"] == 4
    else:
        assert not target.exists()


def test_a_save_replaces_the_file_whole(tmp_path: Path) -> None:
    target = tmp_path / "last.ckpt"
    io = AtomicCheckpointIO()
    io.save_checkpoint({"global_step": 1}, target)
    io.save_checkpoint({"global_step": 2, "w": torch.arange(4)}, target)
    assert _ckpt(target)["global_step"] == 2
    assert oct(target.stat().st_mode & 0o777) == oct(0o666 & ~_umask())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.ckpt"]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_fit_installs_it_but_keeps_the_users_own_checkpoint_io() -> None:
    import lightning.pytorch as pl
    from lightning.pytorch.plugins.io import TorchCheckpointIO

    class Mine(TorchCheckpointIO):
        pass

    plain = pl.Trainer(logger=False, accelerator="cpu", enable_progress_bar=False)
    assert install_atomic_checkpoint_io(plain)
    assert isinstance(plain.strategy.checkpoint_io, AtomicCheckpointIO)
    mine = Mine()
    theirs = pl.Trainer(logger=False, accelerator="cpu", plugins=[mine])
    assert not install_atomic_checkpoint_io(theirs)
    assert theirs.strategy.checkpoint_io is mine


# ---------------------------------------------------------------- full and read-only disks
@pytest.fixture(scope="session")
def can_mount(tmp_path_factory: pytest.TempPathFactory) -> bool:
    """Whether this process may mount a tmpfs (probed once)."""
    where = tmp_path_factory.mktemp("probe-mount")
    try:
        done = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(where)],
            capture_output=True,
            check=False,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return False
    if done.returncode != 0:
        return False
    subprocess.run(["umount", str(where)], check=False, timeout=10)
    return True


@pytest.fixture
def small_disk(tmp_path: Path, can_mount: bool) -> Iterator[Any]:
    """``mount(size, read_only)``: a tmpfs under ``tmp_path`` (unmounted afterwards)."""
    if not can_mount:
        pytest.skip("cannot mount a tmpfs here; the patched-I/O cases stand in for it")
    mounted: list[Path] = []

    def mount(size: str, read_only: bool = False) -> Path:
        where = tmp_path / f"disk{len(mounted)}"
        where.mkdir()
        opts = f"size={size}" + (",ro" if read_only else "")
        subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)], check=True)
        mounted.append(where)
        return where

    yield mount
    for where in mounted:
        subprocess.run(["umount", "-l", str(where)], check=False)


def test_fit_on_a_real_full_disk_keeps_the_first_checkpoint(small_disk: Any) -> None:
    """A 1.7 MB tmpfs: the first checkpoint (1.15 MB) fits, ``last.ckpt`` does not."""
    root = small_disk("1700k") / "run"
    res = fit(root, "--trainer.max_steps", "4")
    one_line_error(res, "last.ckpt", "no space left on device")
    (good,) = root.rglob("epoch=*.ckpt")
    assert _ckpt(good)["global_step"] == 2
    assert not (root / "checkpoints" / "last.ckpt").exists()
    _no_partial(root)


def test_fit_on_a_real_read_only_disk_says_so(small_disk: Any) -> None:
    root = small_disk("64k", read_only=True) / "run"
    res = fit(root, "--trainer.max_steps", "2")
    one_line_error(res, root.name, "read-only file system")


@pytest.mark.parametrize(
    ("fail_at", "named", "kept"),
    [
        (1, "epoch=0-step=2.ckpt", {}),
        (2, "last.ckpt", {"epoch=0-step=2.ckpt": 2}),
        (4, "last.ckpt", {"epoch=1-step=4.ckpt": 4, "last.ckpt": 2}),
    ],
    ids=["first-save", "second-save", "fourth-save"],
)
def test_fit_on_a_full_disk_keeps_every_good_checkpoint(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    fail_at: int,
    named: str,
    kept: dict[str, int],
) -> None:
    """ENOSPC at the n-th checkpoint save (patched ``torch.save``, half a file written)."""
    real_save = torch.save
    calls = {"n": 0}

    def save(obj: Any, f: Any, *args: Any, **kwargs: Any) -> None:
        calls["n"] += 1
        if calls["n"] == fail_at:
            f.write(b"half")
            raise OSError(errno.ENOSPC, "No space left on device")
        real_save(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", save)
    root = tmp_path / "run"
    res = fit(root, "--trainer.max_steps", "6")
    monkeypatch.undo()
    line = one_line_error(res, named, "no space left on device")
    assert f"cannot write {root / 'checkpoints' / named}: no space left on device" in line
    found = {p.name: _ckpt(p)["global_step"] for p in (root / "checkpoints").glob("*.ckpt")}
    assert found == kept
    _no_partial(root)


# ---------------------------------------------------------------- resume to new limits
@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Checkpoints at an epoch end (step 4), cut short (step 3), and fresh runs to 8 steps."""
    base = tmp_path_factory.mktemp("limits")
    out: dict[str, Path] = {}
    for name, steps in (("ended", "4"), ("cut", "3")):
        res = fit(base / name, "--trainer.max_steps", steps)
        assert res.code == 0, res.err[-2000:]
    out["last@4"] = base / "ended" / "checkpoints" / "last.ckpt"
    out["epoch@4"] = base / "ended" / "checkpoints" / "epoch=1-step=4.ckpt"
    out["last@3"] = base / "cut" / "checkpoints" / "last.ckpt"
    for name, limit in LIMITS.items():
        res = fit(base / f"fresh-{name}", *limit)
        assert res.code == 0, res.err[-2000:]
        out[f"fresh-{name}"] = base / f"fresh-{name}" / "checkpoints" / "last.ckpt"
    for path in out.values():
        path.chmod(0o444)
    return out


LIMITS = {
    "max_epochs": ["--trainer.max_steps", "-1", "--trainer.max_epochs", "4"],
    "max_steps": ["--trainer.max_steps", "8"],
}


@pytest.mark.parametrize("limit", list(LIMITS))
@pytest.mark.parametrize("start", ["last@4", "epoch@4", "last@3"])
def test_a_resumed_run_trains_to_the_new_limit_like_a_fresh_one(
    tmp_path: Path, runs: dict[str, Path], start: str, limit: str
) -> None:
    """Resumed with a larger limit, a run ends at the fresh run's step, on its weights."""
    source = runs[start]
    kept = Untouched(source.parent.parent)
    res = fit(tmp_path / "resumed", *LIMITS[limit], "--ckpt_path", source)
    assert res.code == 0, res.err[-2000:]
    assert "Traceback" not in res.err
    (last,) = (tmp_path / "resumed").rglob("last.ckpt")
    assert f"checkpoint: {last}" in res.err
    fresh, resumed = _ckpt(runs[f"fresh-{limit}"]), _ckpt(last)
    assert (resumed["global_step"], resumed["epoch"]) == (8, 3)
    assert (resumed["global_step"], resumed["epoch"]) == (fresh["global_step"], fresh["epoch"])
    for key, value in fresh["state_dict"].items():
        assert torch.equal(value, resumed["state_dict"][key]), key
    kept.check()


# ---------------------------------------------------------------- enable_checkpointing false
def _files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file())


def test_no_checkpointing_is_honoured_and_said(tmp_path: Path) -> None:
    root = tmp_path / "run"
    res = fit(root, "--trainer.max_steps", "2", "--trainer.enable_checkpointing", "false")
    assert res.code == 0, res.err[-2000:]
    assert "no checkpoint written (trainer.enable_checkpointing is false)" in res.err
    assert "error:" not in res.err and "Traceback" not in res.err
    assert not list(tmp_path.rglob("*.ckpt"))


def test_no_checkpointing_resumes_from_a_good_checkpoint(tmp_path: Path, ckpt: Path) -> None:
    kept = Untouched(ckpt)
    res = fit(
        tmp_path / "run",
        "--trainer.max_steps",
        "4",
        "--trainer.enable_checkpointing",
        "false",
        "--ckpt_path",
        ckpt,
    )
    assert res.code == 0, res.err[-2000:]
    assert f"note: {ckpt}:" in res.err  # the resume read it
    assert "no checkpoint written (trainer.enable_checkpointing is false); trained 4 steps" in (
        res.err
    )
    assert "error:" not in res.err and "Traceback" not in res.err
    assert not list(tmp_path.rglob("*.ckpt"))
    kept.check()


def test_the_smoke_recipe_runs_and_writes_nothing(tmp_path: Path) -> None:
    """``--config X --config trainer/smoke``, as the recipe documents: exit 0, no file."""
    before = _files(tmp_path)
    res = run("fit", "--config", TINY_RECIPE, "--config", "trainer/smoke")
    assert res.code == 0, res.err[-2000:]
    assert "no checkpoint written" in res.err and "error:" not in res.err
    assert _files(tmp_path) == before


def test_engine_fit_without_checkpointing_says_it_needs_one(tmp_path: Path) -> None:
    with pytest.raises(engine.EngineError, match=r"trainer\.enable_checkpointing: false"):
        engine.fit(
            [TINY_RECIPE],
            {
                "trainer.max_steps": 1,
                "trainer.enable_checkpointing": False,
                "trainer.default_root_dir": str(tmp_path),
            },
            save_config=False,
        )


# ---------------------------------------------------------------- a folder per run
@pytest.mark.parametrize("runs_before", [1, 2])
def test_a_second_fit_into_a_used_root_gets_its_own_folder(
    tmp_path: Path, runs_before: int
) -> None:
    root = tmp_path / "root"
    for _ in range(runs_before):
        assert fit(root, "--trainer.max_steps", "2").code == 0
    earlier = Untouched(*_files(root))
    res = fit(root, "--trainer.max_steps", "2", "--seed_everything", "5")
    assert res.code == 0, res.err[-2000:]
    folder = root / f"version_{runs_before}"
    assert f"checkpoint: {folder / 'checkpoints' / 'last.ckpt'}" in res.err
    assert (folder / "checkpoints" / "last.ckpt").is_file()
    assert "seed_everything: 5" in (folder / "config.yaml").read_text()
    assert not list(root.rglob("last-v*.ckpt"))
    earlier.check()


def test_resuming_into_the_same_root_keeps_the_checkpoint_it_resumes_from(tmp_path: Path) -> None:
    root = tmp_path / "root"
    assert fit(root, "--trainer.max_steps", "2").code == 0
    first = root / "checkpoints" / "last.ckpt"
    earlier = Untouched(*_files(root))
    res = fit(root, "--trainer.max_steps", "4", "--ckpt_path", first)
    assert res.code == 0, res.err[-2000:]
    assert _ckpt(root / "version_1" / "checkpoints" / "last.ckpt")["global_step"] == 4
    earlier.check()
