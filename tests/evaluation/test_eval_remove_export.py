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
from blindkit.data.io import read_image, write_png
from blindkit.evaluation.export import export_model, export_module
from blindkit.evaluation.removal import RemovalError, decode_without_mask, remove_objects, work_size


def _images(root: Path) -> dict[str, Path]:
    g = torch.Generator().manual_seed(0)
    files = {}
    for name, (h, w) in {"odd": (37, 45), "square": (32, 32)}.items():
        files[name] = write_png(root / f"{name}.png", torch.rand(3, h, w, generator=g))
    return files


def test_work_size_rounds_to_multiples_of_eight() -> None:
    assert work_size(480, 640, 64) == (48, 64)
    assert work_size(37, 45, 32) == (24, 32)
    assert work_size(10, 1000, 64) == (8, 64)


def test_remove_cli_round_trip(tiny_ckpts: dict[str, Path], tmp_path: Path) -> None:
    files = _images(tmp_path / "in")
    out = tmp_path / "out"
    rc = blindkit_main(
        [
            "remove",
            "--ckpt",
            str(tiny_ckpts["blind"]),
            str(tmp_path / "in"),
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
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


def test_remove_with_a_working_size_keeps_the_resolution(
    tiny_ckpts: dict[str, Path], tmp_path: Path
) -> None:
    files = _images(tmp_path / "in")
    net = load_vqvae(tiny_ckpts["blind"])
    written = remove_objects(net, [files["odd"]], tmp_path / "out", size=16, progress=False)
    assert read_image(written[0]).shape == (3, 37, 45)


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


def test_remove_never_replaces_an_existing_output_silently(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = _images(tmp_path / "in")
    out = tmp_path / "out"
    out.mkdir()
    mine = out / "odd.png"
    mine.write_bytes(b"the user's own file")
    args = ["remove", "--ckpt", str(tiny_ckpts["blind"]), str(tmp_path / "in"), "--out", str(out)]
    assert blindkit_main([*args, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{mine} already exists" in err[0] and "--overwrite" in err[0], err
    assert mine.read_bytes() == b"the user's own file"
    assert not (out / "square.png").exists()  # refused before any image was written
    assert blindkit_main([*args, "--no-progress", "--overwrite"]) == 0
    assert read_image(mine).shape == read_image(files["odd"]).shape
    net = load_vqvae(tiny_ckpts["blind"])
    with pytest.raises(RemovalError, match=r"square\.png already exists \(and 1 more\)"):
        remove_objects(net, [files["square"], files["odd"]], out, progress=False)


@pytest.mark.parametrize("where", ["file", "under-file"])
def test_remove_out_under_a_file_is_one_line(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], where: str
) -> None:
    _images(tmp_path / "in")
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    out = blocker if where == "file" else blocker / "sub"
    args = ["remove", "--ckpt", str(tiny_ckpts["blind"]), str(tmp_path / "in"), "--out", str(out)]
    assert blindkit_main([*args, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--out {out}" in err[0] and "Traceback" not in err[0], err
    assert blocker.read_text() == "x"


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


@pytest.mark.parametrize("part", ["encoder", "full"])
def test_onnx_export_matches_eager(tiny_ckpts: dict[str, Path], tmp_path: Path, part: str) -> None:
    out = tmp_path / f"{part}.onnx"
    rc = blindkit_main(
        [
            "export",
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
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert meta["blindkit_part"] == part
    assert json.loads(meta["blindkit_net_config"]) == net.config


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
