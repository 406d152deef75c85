"""``blindkit export --out``: paths that cannot be written, existing files, ONNX metadata.

An ``--out`` under a file, in a read-only folder or on a full disk is one line naming the path
and the OS's reason; the file is written whole or not at all (no partial file is left, an
older file is kept); an existing ``--out`` is refused without ``--overwrite``; a name that is
not UTF-8 is written (in a subprocess: never a signal). The exported ONNX file's metadata
says the network's own channel count, ``(B, 1, H, W)`` for a grey model.

Full and read-only disks are a small tmpfs the test mounts itself; where mounting does not
work, the I/O layer is patched to raise ``ENOSPC`` or ``EROFS`` instead (the case says so).
"""

from __future__ import annotations

import copy
import errno
import json
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import torch
from reliability_helpers import NON_UTF8, Untouched, non_utf8, one_line_error, run, run_process

from blindkit.evaluation.export import export_metadata
from blindkit.models.vqvae2 import VQVAE2

NET_KEY = "blindkit_net_config"
TS = ("--format", "torchscript")


def _export(ckpt: Path, out: Path | str, *extra: str) -> Any:
    return run("export", "--ckpt", ckpt, *TS, "--out", out, "--example-size", "32", *extra)


def _mount(folder: Path, options: str) -> bool:
    folder.mkdir(parents=True, exist_ok=True)
    cmd = ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)]
    try:
        return subprocess.run(cmd, capture_output=True, check=False).returncode == 0
    except OSError:
        return False


def _umount(folder: Path) -> None:
    subprocess.run(["umount", str(folder)], capture_output=True, check=False)


@pytest.fixture(scope="session")
def can_mount(tmp_path_factory: pytest.TempPathFactory) -> bool:
    """Whether this session may mount a tmpfs (root, or a container that allows it).

    ``BLINDKIT_TEST_NO_MOUNT=1`` tries the patched I/O layer instead.
    """
    if os.environ.get("BLINDKIT_TEST_NO_MOUNT", "") not in ("", "0"):
        return False
    probe = tmp_path_factory.mktemp("mount-probe")
    ok = _mount(probe, "size=64k")
    if ok:
        _umount(probe)
    return ok


@pytest.fixture
def disk(
    request: pytest.FixtureRequest, can_mount: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> Iterator[Path]:
    """A folder on a full (``"full"``) or read-only (``"ro"``) disk, holding ``old.pt``.

    A 32 KiB tmpfs (remounted read-only for ``"ro"``); where mounting is not allowed, a
    plain folder whose writes fail with ENOSPC / EROFS (``os.fsync`` / ``os.replace`` of the
    I/O layer patched).
    """
    kind = request.param
    folder = tmp_path / "disk"
    mounted = can_mount and _mount(folder, "size=32k")
    if not mounted:
        folder.mkdir(exist_ok=True)
    (folder / "old.pt").write_bytes(b"an earlier export")
    if mounted and kind == "ro":
        subprocess.run(["mount", "-o", "remount,ro", str(folder)], check=True)
    elif not mounted:
        code = errno.ENOSPC if kind == "full" else errno.EROFS
        name = "fsync" if kind == "full" else "replace"

        def fail(*args: Any, **kwargs: Any) -> None:
            raise OSError(code, os.strerror(code))

        monkeypatch.setattr(os, name, fail)
    try:
        yield folder
    finally:
        if mounted:
            _umount(folder)


@pytest.mark.parametrize(
    ("disk", "reason"),
    [("full", "no space left on device"), ("ro", "read-only file system")],
    indirect=["disk"],
    ids=["full-disk", "read-only-disk"],
)
@pytest.mark.parametrize("name", ["old.pt", "new.pt"])
def test_unwritable_disk(disk: Path, reason: str, name: str, ckpt: Path) -> None:
    out = disk / name
    keep = Untouched(ckpt, disk)
    res = _export(ckpt, out, "--overwrite")
    one_line_error(res, out, reason)
    keep.check()  # the earlier export is kept, and no partial file is left
    assert sorted(p.name for p in disk.iterdir()) == ["old.pt"]


def test_out_under_a_file(ckpt: Path, tmp_path: Path) -> None:
    parent = tmp_path / "notes.txt"
    parent.write_text("mine")
    out = parent / "enc.pt"
    keep = Untouched(ckpt, parent)
    one_line_error(_export(ckpt, out), out, parent, "not a directory")
    keep.check()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a folder without write bits")
def test_out_in_a_folder_without_write_permission(ckpt: Path, tmp_path: Path) -> None:
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o555)
    out = folder / "enc.pt"
    try:
        one_line_error(_export(ckpt, out), out, "permission denied")
        assert not any(folder.iterdir())
    finally:
        folder.chmod(0o755)


def test_existing_out_is_refused_without_overwrite(ckpt: Path, tmp_path: Path) -> None:
    out = tmp_path / "enc.pt"
    out.write_bytes(b"mine")
    keep = Untouched(ckpt, out)
    one_line_error(_export(ckpt, out), out, "--overwrite")
    keep.check()


def test_existing_out_is_replaced_with_overwrite(ckpt: Path, tmp_path: Path) -> None:
    out = tmp_path / "enc.pt"
    out.write_bytes(b"mine")
    keep = Untouched(ckpt)
    res = _export(ckpt, out, "--overwrite")
    assert res.code == 0, res.err
    module = torch.jit.load(str(out))
    assert module(torch.rand(1, 3, 32, 32)).shape[1] > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["enc.pt"]  # no temporary left
    keep.check()


@pytest.mark.parametrize("where", ["file-name", "folder-name"])
def test_non_utf8_out(where: str, ckpt: Path, tmp_path: Path) -> None:
    """A name that is not UTF-8 is written (subprocess: exit 0 or 2, never a signal)."""
    raw = os.fsencode(tmp_path)
    out = raw + b"/enc" + NON_UTF8 + b".pt"
    if where == "folder-name":
        out = raw + b"/dir" + NON_UTF8 + b"/enc.pt"
    keep = Untouched(ckpt)
    res = run_process("export", "--ckpt", ckpt, *TS, "--out", out, "--example-size", "32")
    assert res.code in (0, 2), res.err
    assert "Traceback" not in res.err
    assert res.code == 0, res.err
    assert os.path.isfile(out)
    expected = non_utf8(tmp_path, "enc", ".pt") if where == "file-name" else None
    assert expected is None or expected.is_file()
    keep.check()


def _gray(ckpt_dict: dict[str, Any], path: Path) -> Path:
    c = copy.deepcopy(ckpt_dict)
    c[NET_KEY] = {**c[NET_KEY], "in_channels": 1}
    net = VQVAE2(**c[NET_KEY]).state_dict()
    c["state_dict"] = {k: v for k, v in c["state_dict"].items() if not k.startswith("net.")}
    c["state_dict"].update({f"net.{k}": v for k, v in net.items()})
    torch.save(c, path)
    return path


@pytest.mark.parametrize("channels", [1, 3])
def test_onnx_metadata_says_the_channels(
    channels: int, ckpt: Path, ckpt_dict: dict, tmp_path: Path
) -> None:
    pytest.importorskip("onnxscript", reason="ONNX export needs onnxscript")
    onnx = pytest.importorskip("onnx")
    source = ckpt if channels == 3 else _gray(ckpt_dict, tmp_path / "gray.ckpt")
    out = tmp_path / "enc.onnx"
    keep = Untouched(source)
    res = run("export", "--ckpt", source, "--format", "onnx", "--out", out, "--example-size", "32")
    assert res.code == 0, res.err
    model = onnx.load(str(out))
    meta = {p.key: p.value for p in model.metadata_props}
    assert f"(B, {channels}, H, W)" in meta["blindkit_input"]
    assert json.loads(meta["blindkit_net_config"]).get("in_channels", 3) == channels
    assert model.graph.input[0].type.tensor_type.shape.dim[1].dim_value == channels
    keep.check()


@pytest.mark.parametrize("channels", [1, 3])
def test_full_part_metadata_says_the_channels(channels: int) -> None:
    net = VQVAE2(in_channels=channels, channels=8, res_channels=4, embed_dim=4, num_codes=8)
    meta = export_metadata(net, "full")
    assert f"image: (B, {channels}, H, W)" in meta["blindkit_input"]
    assert f"reconstruction: (B, {channels}, H, W)" in meta["blindkit_output"]
