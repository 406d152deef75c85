from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from blindkit.checkpoint import TRAIN_SIZE_KEY, CheckpointError, load_checkpoint, load_vqvae
from blindkit.checkpoint import train_size as saved_train_size
from blindkit.cli import main as blindkit_main
from blindkit.data.io import read_image, write_png
from blindkit.evaluation import removal
from blindkit.evaluation.removal import RemovalError, decode_without_mask, work_size
from blindkit.evaluation.removal_batch import remove_objects
from blindkit.evaluation.staging import StagedFolder

#: Mixed sizes: repeated ones form batches, odd ones pad, (33, 31) and (37, 45) share a
#: padded size in native mode.
MIXED = [(37, 45), (32, 32), (37, 45), (40, 24), (32, 32), (33, 31), (37, 45), (32, 32), (48, 64)]


def _images(root: Path) -> dict[str, Path]:
    g = torch.Generator().manual_seed(0)
    files = {}
    for name, (h, w) in {"odd": (37, 45), "square": (32, 32)}.items():
        files[name] = write_png(root / f"{name}.png", torch.rand(3, h, w, generator=g))
    return files


def _mixed(root: Path) -> list[Path]:
    g = torch.Generator().manual_seed(1)
    return [
        write_png(root / f"im{i}.png", torch.rand(3, h, w, generator=g))
        for i, (h, w) in enumerate(MIXED)
    ]


def _remove(ckpt: Path, *args: str) -> list[str]:
    return ["remove", "--ckpt", str(ckpt), *args, "--no-progress"]


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_work_size_rounds_to_multiples_of_eight() -> None:
    assert work_size(480, 640, 64) == (48, 64)
    assert work_size(37, 45, 32) == (24, 32)
    assert work_size(10, 1000, 64) == (8, 64)


def test_checkpoints_record_their_training_size(tiny_ckpts: dict[str, Path]) -> None:
    for ckpt in tiny_ckpts.values():
        assert saved_train_size(load_checkpoint(ckpt), ckpt) == (32, 32)


@pytest.mark.parametrize("bad", [[32], [32, 0], ["32", 32], "32", [True, 32]])
def test_a_malformed_training_size_is_one_line(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], bad: object
) -> None:
    ckpt = torch.load(tiny_ckpts["blind"], weights_only=True)
    ckpt[TRAIN_SIZE_KEY] = bad
    path = tmp_path / "bad.ckpt"
    torch.save(ckpt, path)
    with pytest.raises(CheckpointError, match=TRAIN_SIZE_KEY):
        saved_train_size(load_checkpoint(path), path)
    (tmp_path / "in").mkdir()
    write_png(tmp_path / "in" / "a.png", torch.rand(3, 8, 8))
    assert blindkit_main(_remove(path, str(tmp_path / "in"), "--out", str(tmp_path / "o"))) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and TRAIN_SIZE_KEY in err[0], err
    assert not (tmp_path / "o").exists()


def test_remove_native_round_trip(tiny_ckpts: dict[str, Path], tmp_path: Path) -> None:
    files = _images(tmp_path / "in")
    out = tmp_path / "out"
    args = _remove(tiny_ckpts["blind"], str(tmp_path / "in"), "--out", str(out), "--size", "native")
    assert blindkit_main(args) == 0
    net = load_vqvae(tiny_ckpts["blind"])
    for name, src in files.items():
        x = read_image(src)
        y = read_image(out / f"{name}.png")
        assert y.shape == x.shape  # the input's resolution
        ref = decode_without_mask(net, x.unsqueeze(0))[0]
        assert (y - ref).abs().max().item() <= 0.5 / 255 + 1e-6  # only the 8-bit rounding
    # A multiple of 8 is decoded as is: the output is the plain reconstruction.
    x = read_image(files["square"]).unsqueeze(0)
    with torch.no_grad():
        plain = net(x, update=False)[0].clamp(0, 1)
    assert torch.allclose(decode_without_mask(net, x), plain)


def test_remove_works_at_the_training_size_by_default(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    g = torch.Generator().manual_seed(3)
    src = write_png(tmp_path / "in" / "big.png", torch.rand(3, 64, 80, generator=g))
    out = tmp_path / "out"
    assert blindkit_main(_remove(tiny_ckpts["blind"], str(src), "--out", str(out))) == 0
    assert "training size, longer side 32 px" in capsys.readouterr().out
    net = load_vqvae(tiny_ckpts["blind"])
    x = read_image(src).unsqueeze(0)
    y = read_image(out / "big.png")
    assert y.shape == (3, 64, 80)  # resized back to the input's size
    at_train = decode_without_mask(net, x, size=32)[0]
    native = decode_without_mask(net, x)[0]
    assert (y - at_train).abs().max().item() <= 0.5 / 255 + 1e-6
    assert (at_train - native).abs().max().item() > 2 / 255  # a different policy indeed
    # --size native keeps the old behaviour.
    args = _remove(tiny_ckpts["blind"], str(src), "--out", str(out), "--size", "native")
    assert blindkit_main([*args, "--overwrite"]) == 0
    assert (read_image(out / "big.png") - native).abs().max().item() <= 0.5 / 255 + 1e-6


def test_an_older_checkpoint_falls_back_to_native_with_a_note(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ckpt = torch.load(tiny_ckpts["blind"], weights_only=True)
    del ckpt[TRAIN_SIZE_KEY]
    old = tmp_path / "old.ckpt"
    torch.save(ckpt, old)
    files = _images(tmp_path / "in")
    out = tmp_path / "out"
    assert blindkit_main(_remove(old, str(tmp_path / "in"), "--out", str(out))) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "note:" in err[0] and "--size native" in err[0], err
    net = load_vqvae(old)
    x = read_image(files["odd"]).unsqueeze(0)
    ref = decode_without_mask(net, x)[0]
    assert (read_image(out / "odd.png") - ref).abs().max().item() <= 0.5 / 255 + 1e-6


@pytest.mark.parametrize("size", [None, 24])
def test_batched_writes_the_same_files_as_one_at_a_time(
    tiny_ckpts: dict[str, Path], tmp_path: Path, size: int | None
) -> None:
    _mixed(tmp_path / "in")
    net = load_vqvae(tiny_ckpts["blind"])
    runs = {"one": (1, 0), "batched": (3, 0), "workers": (4, 2), "tiny-buffer": (2, 1)}
    outs = {}
    for name, (batch, workers) in runs.items():
        outs[name] = tmp_path / name
        written = remove_objects(
            net,
            [tmp_path / "in"],
            outs[name],
            size=size,
            progress=False,
            batch_size=batch,
            workers=workers,
            precision="32",
        )
        assert [p.name for p in written] == [f"im{i}.png" for i in range(len(MIXED))]
    one = _files(outs["one"])
    for name, folder in outs.items():
        assert _files(folder) == one, name  # byte for byte
    for i, (h, w) in enumerate(MIXED):
        assert read_image(outs["one"] / f"im{i}.png").shape == (3, h, w)


def test_bf16_runs_and_stays_near_fp32(tiny_ckpts: dict[str, Path], tmp_path: Path) -> None:
    _mixed(tmp_path / "in")
    net = load_vqvae(tiny_ckpts["blind"])
    a = remove_objects(net, [tmp_path / "in"], tmp_path / "a", progress=False, workers=0)
    b = remove_objects(
        net, [tmp_path / "in"], tmp_path / "b", progress=False, workers=0, precision="bf16"
    )
    for pa, pb in zip(a, b, strict=True):
        ya, yb = read_image(pa), read_image(pb)
        assert ya.shape == yb.shape
        assert (ya - yb).abs().mean().item() < 0.1


def test_remove_errors_name_the_file(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "broken.png"
    bad.write_text("not a png")
    rc = blindkit_main(
        ["remove", "--ckpt", str(tiny_ckpts["blind"]), str(bad), "--out", str(tmp_path / "o")]
    )
    assert rc == 2
    assert "broken.png" in capsys.readouterr().err
    net = load_vqvae(tiny_ckpts["blind"])
    with pytest.raises(RemovalError, match="does not exist"):
        remove_objects(net, [tmp_path / "missing.png"], tmp_path / "o", progress=False)
    (tmp_path / "empty").mkdir()
    with pytest.raises(RemovalError, match="holds no image"):
        remove_objects(net, [tmp_path / "empty"], tmp_path / "o", progress=False)
    files = _images(tmp_path / "in")
    clash = tmp_path / "in2" / "odd.jpg"
    clash.parent.mkdir()
    clash.write_bytes(files["odd"].read_bytes())
    with pytest.raises(RemovalError, match="would both be written"):
        remove_objects(net, [files["odd"], clash], tmp_path / "o", progress=False)
    with pytest.raises(RemovalError, match="overwrite the input"):
        remove_objects(net, [files["odd"]], tmp_path / "in", progress=False)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("workers", [0, 2])
def test_an_image_that_fails_mid_run_leaves_the_output_as_it_was(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], workers: int
) -> None:
    _mixed(tmp_path / "in")
    corrupt = tmp_path / "in" / "im4.png"  # a PNG signature, so it passes the early check
    corrupt.write_bytes(corrupt.read_bytes()[:60])
    out = tmp_path / "out"
    out.mkdir()
    (out / "im0.png").write_bytes(b"an old result")
    (out / "notes.txt").write_text("mine")
    before = _files(out)
    args = _remove(tiny_ckpts["blind"], str(tmp_path / "in"), "--out", str(out), "--overwrite")
    assert blindkit_main([*args, "--workers", str(workers), "--batch-size", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "im4.png" in err[0] and "Traceback" not in err[0], err
    assert _files(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "out"]  # no partial folder


def test_an_interrupted_run_leaves_the_old_results(
    tiny_ckpts: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    _mixed(tmp_path / "in")
    out = tmp_path / "out"
    args = _remove(
        tiny_ckpts["blind"], str(tmp_path / "in"), "--out", str(out), "--batch-size", "2"
    )
    assert blindkit_main([*args, "--workers", "0"]) == 0
    before = _files(out)
    calls = []
    real = removal.run_network

    def interrupted(*a: object, **k: object) -> torch.Tensor:
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr("blindkit.evaluation.removal_batch.run_network", interrupted)
    rc = blindkit_main([*args, "--overwrite", "--size", "native", "--workers", "1"])
    assert rc == 130 and len(calls) == 3
    assert "interrupted" in capsys.readouterr().err
    assert _files(out) == before  # not one file replaced
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "out"]


def test_remove_never_replaces_an_existing_output_silently(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = _images(tmp_path / "in")
    out = tmp_path / "out"
    out.mkdir()
    mine = out / "odd.png"
    mine.write_bytes(b"the user's own file")
    (out / "other.txt").write_text("kept")
    args = _remove(tiny_ckpts["blind"], str(tmp_path / "in"), "--out", str(out))
    assert blindkit_main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{mine} already exists" in err[0] and "--overwrite" in err[0], err
    assert mine.read_bytes() == b"the user's own file"
    assert not (out / "square.png").exists()  # refused before any image was written
    assert blindkit_main([*args, "--overwrite"]) == 0
    assert read_image(mine).shape == read_image(files["odd"]).shape
    assert (out / "other.txt").read_text() == "kept"  # files remove does not write are kept
    net = load_vqvae(tiny_ckpts["blind"])
    with pytest.raises(RemovalError, match=r"square\.png already exists \(and 1 more\)"):
        remove_objects(net, [files["square"], files["odd"]], out, progress=False)


def test_the_input_folder_is_refused_as_out(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "in"
    src.mkdir()
    write_png(src / "a.png", torch.rand(3, 16, 16))
    (src / "b.jpg").write_bytes((src / "a.png").read_bytes())
    before = _files(src)
    for out in (str(src), str(src) + "/", str(src / ".." / "in")):
        assert (
            blindkit_main(
                [
                    *_remove(tiny_ckpts["blind"], str(src / "b.jpg"), str(src), "--out", out),
                    "--overwrite",
                ]
            )
            == 2
        )
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "input folder" in err[0], err
    assert _files(src) == before


@pytest.mark.parametrize("where", ["file", "under-file"])
def test_remove_out_under_a_file_is_one_line(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], where: str
) -> None:
    _images(tmp_path / "in")
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    out = blocker if where == "file" else blocker / "sub"
    assert blindkit_main(_remove(tiny_ckpts["blind"], str(tmp_path / "in"), "--out", str(out))) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--out {out}" in err[0] and "Traceback" not in err[0], err
    assert blocker.read_text() == "x"


@pytest.mark.parametrize(
    ("option", "value", "says"),
    [
        ("--batch-size", "0", "between 1 and 4096"),
        ("--workers", "-1", "between 0 and 64"),
        ("--precision", "16", "invalid choice"),
        ("--size", "big", "'train' or 'native'"),
        ("--size", "4", "between 8 and 8192"),
    ],
)
def test_bad_options_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str, value: str, says: str
) -> None:
    args = ["remove", "x.png", "--ckpt", "x.ckpt", "--out", str(tmp_path / "o"), option, value]
    with pytest.raises(SystemExit) as exc:
        blindkit_main(args)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and option in err[0] and says in err[0], err


def test_staged_folder_commits_whole_or_not_at_all(tmp_path: Path) -> None:
    target = tmp_path / "new"
    with StagedFolder(target) as staged:
        staged.path("a.txt").write_text("1")
        assert not target.exists()  # nothing appears before the end
    assert _files(target) == {"a.txt": b"1"}
    (target / "keep.txt").write_text("k")
    with pytest.raises(RuntimeError), StagedFolder(target) as staged:
        staged.path("a.txt").write_text("2")
        raise RuntimeError("boom")
    assert _files(target) == {"a.txt": b"1", "keep.txt": b"k"}
    with StagedFolder(target) as staged:
        staged.path("a.txt").write_text("3")
        staged.path("b.txt").write_text("4")
    assert _files(target) == {"a.txt": b"3", "b.txt": b"4", "keep.txt": b"k"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new"]
    with pytest.raises(ValueError, match="plain file name"), StagedFolder(target) as staged:
        staged.path("../escape.txt")


_SLOW_PLUGIN = """
import time
import blindkit.evaluation.removal_batch as rb

_real = rb.run_network


def _slow(*args, **kwargs):
    time.sleep(0.2)
    return _real(*args, **kwargs)


rb.run_network = _slow
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_mid_run_leaves_the_old_results(
    tiny_ckpts: dict[str, Path], tmp_path: Path, sig: signal.Signals
) -> None:
    _mixed(tmp_path / "in")
    out = tmp_path / "out"
    out.mkdir()
    (out / "im0.png").write_bytes(b"an old result")
    plugin = tmp_path / "slow.py"
    plugin.write_text(_SLOW_PLUGIN)
    cmd = [sys.executable, "-m", "blindkit", "--plugins", str(plugin)]
    cmd += _remove(tiny_ckpts["blind"], str(tmp_path / "in"), "--out", str(out), "--overwrite")
    cmd += ["--batch-size", "1", "--workers", "1"]
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2] / "src"))
    proc = subprocess.Popen(
        cmd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # a process group: the signal reaches the workers too
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 60
    while not any(tmp_path.glob(".out.partial-*/*")):  # a first result is staged
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    os.killpg(proc.pid, sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == (130 if sig == signal.SIGINT else 143), err
    assert err.strip().splitlines() == [f"blindkit remove: interrupted; {out} is as it was"]
    assert _files(out) == {"im0.png": b"an old result"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "out", "slow.py"]
