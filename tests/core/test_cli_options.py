"""Out-of-range options and unwritable outputs are one line, before any work starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from blindkit.cli import main

# The checkpoint, overlay set and recipe named here do not exist: an option error must come
# first, so nothing is read.
EVALUATE = ["evaluate", "--ckpt", "none.ckpt", "--overlay-set", "none"]
REMOVE = ["remove", "none.png", "--ckpt", "none.ckpt"]
PREVIEW = ["data", "preview", "--config", "none.yaml"]
EXPORT = ["export", "--ckpt", "none.ckpt", "--format", "onnx"]


@pytest.mark.parametrize(
    ("argv", "option", "expected"),
    [
        ([*EVALUATE, "--out", "{o}", "--batch-size", "0"], "--batch-size", "at least 1, got 0"),
        ([*EVALUATE, "--out", "{o}", "--batch-size", "x"], "--batch-size", "expected an integer"),
        ([*EVALUATE, "--out", "{o}", "--max-images", "0"], "--max-images", "at least 1, got 0"),
        ([*EVALUATE, "--out", "{o}", "--grid-images", "-1"], "--grid-images", "at least 0"),
        ([*EVALUATE, "--out", "{o}", "--inpaint-radius", "-5"], "--inpaint-radius", "above 0"),
        ([*EVALUATE, "--out", "{o}", "--inpaint-radius", "nan"], "--inpaint-radius", "finite"),
        ([*EVALUATE, "--out", "{file}"], "--out", "{file} is a file, not a folder"),
        ([*EVALUATE, "--out", "{file}/sub"], "--out", "{file}/sub is under the file {file}"),
        ([*EVALUATE, "--out", "{o}", "--device", "gpu"], "--device", "'gpu' is not a torch device"),
        ([*REMOVE, "--out", "{o}", "--size", "100000"], "--size", "between 8 and 8192, got 100000"),
        ([*REMOVE, "--out", "{o}", "--size", "4"], "--size", "between 8 and 8192, got 4"),
        ([*REMOVE, "--out", "{o}", "--device", "cuda:99"], "--device", "cuda:99"),
        ([*PREVIEW, "--out", "{o}.png", "--n", "0"], "--n", "between 1 and 1024, got 0"),
        ([*PREVIEW, "--out", "{file}/g.png"], "--out", "{file}/g.png is under the file {file}"),
        ([*PREVIEW, "--out", "{tmp}"], "--out", "{tmp} is a folder; give a file name"),
        ([*EXPORT, "--out", "{o}.onnx", "--opset", "3"], "--opset", "between 18 and 23, got 3"),
        ([*EXPORT, "--out", "{o}.onnx", "--example-size", "0"], "--example-size", "got 0"),
    ],
)
def test_bad_options_are_one_line_before_any_work(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    option: str,
    expected: str,
) -> None:
    file = tmp_path / "a-file"
    file.write_text("mine")
    names = {"o": str(tmp_path / "out"), "file": str(file), "tmp": str(tmp_path)}
    argv = [a.format(**names) for a in argv]
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1, err
    assert f"argument {option}: " in err[0] and expected.format(**names) in err[0], err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]  # nothing written
    assert file.read_text() == "mine"
