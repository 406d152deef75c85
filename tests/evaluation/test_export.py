from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from blindkit.checkpoint import load_vqvae
from blindkit.cli import main as blindkit_main
from blindkit.evaluation.export import export_model, export_module


@pytest.mark.parametrize("how", ["same", "relative", "hardlink"])
def test_export_refuses_to_replace_its_checkpoint(
    tiny_ckpts: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    how: str,
) -> None:
    ckpt = tmp_path / "model.ckpt"
    ckpt.write_bytes(tiny_ckpts["blind"].read_bytes())
    before = ckpt.read_bytes()
    out = str(ckpt)
    if how == "relative":
        monkeypatch.chdir(tmp_path)
        out = "./sub/../model.ckpt"
        (tmp_path / "sub").mkdir()
    elif how == "hardlink":
        (tmp_path / "link.onnx").hardlink_to(ckpt)
        out = str(tmp_path / "link.onnx")
    rc = blindkit_main(["export", "--ckpt", str(ckpt), "--format", "onnx", "--out", out])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "is the checkpoint itself" in err[0], err
    assert ckpt.read_bytes() == before


@pytest.mark.parametrize(("part", "opset"), [("encoder", 18), ("full", 20)])
def test_onnx_export_matches_eager(
    tiny_ckpts: dict[str, Path], tmp_path: Path, part: str, opset: int
) -> None:
    out = tmp_path / f"{part}.onnx"
    rc = blindkit_main(
        [
            "export",
            "--opset",
            str(opset),
            "--ckpt",
            str(tiny_ckpts["blind"]),
            "--format",
            "onnx",
            "--part",
            part,
            "--out",
            str(out),
            "--example-size",
            "32",
        ]
    )
    assert rc == 0
    net = load_vqvae(tiny_ckpts["blind"])
    eager = export_module(net, part)  # type: ignore[arg-type]
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    g = torch.Generator().manual_seed(1)
    for shape in [(1, 3, 32, 32), (3, 3, 32, 32), (2, 3, 48, 40)]:  # dynamic batch, H, W
        x = torch.rand(*shape, generator=g)
        with torch.no_grad():
            ref = eager(x).numpy()
        got = sess.run(None, {"image": x.numpy()})[0]
        assert got.shape == ref.shape
        np.testing.assert_allclose(got, ref, atol=1e-4, rtol=1e-4)
    model = onnx.load(str(out))
    assert [o.version for o in model.opset_import if o.domain in ("", "ai.onnx")] == [opset]
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # one file, no external data
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["blindkit_part"] == part
    assert json.loads(meta["blindkit_net_config"]) == net.config


@pytest.mark.parametrize("part", ["encoder", "full"])
def test_pt2_export_matches_eager(tiny_ckpts: dict[str, Path], tmp_path: Path, part: str) -> None:
    out = tmp_path / f"{part}.pt2"
    args = ["export", "--ckpt", str(tiny_ckpts["blind"]), "--format", "pt2", "--part", part]
    assert blindkit_main([*args, "--out", str(out), "--example-size", "32"]) == 0
    net = load_vqvae(tiny_ckpts["blind"])
    before = {k: v.clone() for k, v in net.state_dict().items()}
    extra = {"blindkit.json": ""}
    loaded = torch.export.load(out, extra_files=extra).module()
    assert json.loads(extra["blindkit.json"])["blindkit_part"] == part
    eager = export_module(net, part)  # type: ignore[arg-type]
    g = torch.Generator().manual_seed(3)
    for shape in [(1, 3, 32, 32), (3, 3, 32, 32), (2, 3, 48, 40)]:  # dynamic batch, H, W
        x = torch.rand(*shape, generator=g)
        with torch.no_grad():
            torch.testing.assert_close(loaded(x), eager(x), atol=1e-5, rtol=1e-5)
    assert all(torch.equal(before[k], v) for k, v in net.state_dict().items())  # no EMA update


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
@pytest.mark.parametrize("part", ["encoder", "full"])
def test_torchscript_export_matches_eager_and_freezes_codebooks(
    tiny_ckpts: dict[str, Path], tmp_path: Path, part: str
) -> None:
    net = load_vqvae(tiny_ckpts["blind"])
    before = {k: v.clone() for k, v in net.state_dict().items()}
    out = export_model(
        net, tmp_path / f"{part}.pt", format="torchscript", part=part, example_size=32
    )  # type: ignore[arg-type]
    assert all(torch.equal(before[k], v) for k, v in net.state_dict().items())  # no EMA update
    extra = {"blindkit.json": ""}
    loaded = torch.jit.load(str(out), _extra_files=extra)
    assert json.loads(extra["blindkit.json"])["blindkit_part"] == part
    x = torch.rand(2, 3, 40, 32, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        torch.testing.assert_close(loaded(x), export_module(net, part)(x), atol=1e-5, rtol=1e-5)  # type: ignore[arg-type]


def test_export_never_replaces_an_existing_file_silently_or_by_halves(
    tiny_ckpts: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    out = tmp_path / "model.pt"
    out.write_bytes(b"an earlier export")
    args = ["export", "--ckpt", str(tiny_ckpts["blind"]), "--format", "torchscript"]
    assert blindkit_main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "already exists" in err[0] and "--overwrite" in err[0], err

    def broken(*a: object, **k: object) -> None:
        raise RuntimeError("tracer exploded\nwith a second line\nand a third")

    monkeypatch.setattr(torch.jit, "trace", broken)
    assert blindkit_main([*args, "--out", str(out), "--overwrite"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tracer exploded" in err[0] and "second line" not in err[0], err
    assert out.read_bytes() == b"an earlier export"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.pt"]  # no partial file
    monkeypatch.undo()
    assert blindkit_main([*args, "--out", str(out), "--overwrite"]) == 0
    assert out.read_bytes() != b"an earlier export"


def test_export_errors(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = blindkit_main(
        [
            "export",
            "--ckpt",
            str(tmp_path / "nope.ckpt"),
            "--format",
            "onnx",
            "--out",
            str(tmp_path / "x.onnx"),
        ]
    )
    assert rc == 2 and "nope.ckpt" in capsys.readouterr().err
    rc = blindkit_main(
        [
            "export",
            "--ckpt",
            str(tiny_ckpts["blind"]),
            "--format",
            "onnx",
            "--out",
            str(tmp_path / "x.onnx"),
            "--example-size",
            "30",
        ]
    )
    assert rc == 2 and "multiple of 8" in capsys.readouterr().err


@pytest.mark.parametrize("opset", ["3", "17", "24"])
def test_a_bad_opset_is_one_line(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], opset: str
) -> None:
    args = ["export", "--ckpt", str(tiny_ckpts["blind"]), "--format", "onnx"]
    with pytest.raises(SystemExit) as exc:
        blindkit_main([*args, "--out", str(tmp_path / "x.onnx"), "--opset", opset])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--opset" in err[0] and "between 18 and 23" in err[0], err
    assert not (tmp_path / "x.onnx").exists()
