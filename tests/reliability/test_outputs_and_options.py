"""Options out of range and outputs that would lose data: one line, before any work.

Every command's numeric options, devices and output paths are checked at parse time; outputs
that exist are refused unless ``--overwrite``; an output equal to an input is refused; and a
run stopped half-way (``KeyboardInterrupt`` while writing) leaves the old result intact.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from reliability_helpers import Untouched, one_line_error, run, write_coco

CARPARK = ["data", "carpark", "--size", "16", "--floors", "1", "--runs", "D1T1"]
CARPARK += ["--cameras", "centre", "--spacing", "8", "--quiet"]


def _overlay_set_args(coco: Path, out: Path) -> list[str | Path]:
    return [
        *("data", "overlay-set", "--annotations", coco / "ann.json", "--images", coco / "images"),
        *("--classes", "car", "--size", "32", "--n", "2", "--held-out-fraction", "0.99"),
        *("--min-area", "16", "--out", out, "--no-progress"),
    ]


#: command -> option -> (bad values, text the error line must hold).
OPTIONS: list[tuple[str, list[str], str]] = [
    ("carpark", ["--size", "4"], "--size"),
    ("carpark", ["--size", "x"], "--size"),
    ("carpark", ["--floors", "0"], "--floors"),
    ("carpark", ["--spacing", "0"], "--spacing"),
    ("carpark", ["--spacing", "nan"], "--spacing"),
    ("carpark", ["--batch", "0"], "--batch"),
    ("carpark", ["--runs", "D1X1"], "D1X1"),
    ("carpark", ["--cameras", "roof"], "roof"),
    ("carpark", ["--only-floors", "9"], "--only-floors"),
    ("carpark", ["--only-floors", "a,b"], "--only-floors"),
    ("carpark", ["--occupancy", "2"], "occupancy"),
    ("carpark", ["--occupancy", "-0.5"], "occupancy"),
    ("carpark", ["--churn", "3"], "churn"),
    ("carpark", ["--fog", "-1"], "fog"),
    ("carpark", ["--pretrain", "-2"], "--pretrain"),
    ("carpark", ["--device", "gpu"], "--device"),
    ("carpark", ["--device", "cuda:7"], "cuda"),
    ("overlay-set", ["--n", "0"], "n"),
    ("overlay-set", ["--n", "-3"], "n"),
    ("overlay-set", ["--size", "0"], "size"),
    ("overlay-set", ["--size", "30"], "30"),
    ("overlay-set", ["--held-out-fraction", "2"], "fraction"),
    ("overlay-set", ["--held-out-fraction", "-0.1"], "fraction"),
    ("overlay-set", ["--held-out-keys", "/no/such/keys.txt"], "/no/such/keys.txt"),
    ("overlay-set", ["--classes", "persn"], "persn"),
    ("overlay-set", ["--on-bad-sample", "ignore"], "--on-bad-sample"),
    ("evaluate", ["--device", "cuda"], "--device"),
    ("evaluate", ["--device", "mps"], "--device"),
    ("evaluate", ["--probe-features", "pca"], "--probe-features"),
    ("evaluate", ["--max-images", "-1"], "--max-images"),
    ("evaluate", ["--batch-size", "1e9"], "--batch-size"),
    ("remove", ["--size", "0"], "--size"),
    ("remove", ["--device", "tpu"], "--device"),
    ("export", ["--format", "pickle"], "--format"),
    ("export", ["--part", "decoder"], "--part"),
]


def _argv(command: str, extra: list[str], tmp: Path, ckpt: Path, overlay: Path) -> list:
    if command == "carpark":
        return [*CARPARK, "--out", tmp / "out", *extra]
    if command == "overlay-set":
        return [*_overlay_set_args(write_coco(tmp / "coco"), tmp / "out"), *extra]
    if command == "evaluate":
        return ["evaluate", "--ckpt", ckpt, "--overlay-set", overlay, "--out", tmp / "out", *extra]
    if command == "remove":
        return ["remove", tmp / "in.png", "--ckpt", ckpt, "--out", tmp / "out", *extra]
    return ["export", "--ckpt", ckpt, "--format", "onnx", "--out", tmp / "out" / "e.onnx", *extra]


@pytest.mark.parametrize(("command", "extra", "text"), OPTIONS)
def test_bad_options_are_one_line_before_any_work(
    command: str, extra: list[str], text: str, ckpt: Path, overlay_set: Path, tmp_path: Path
) -> None:
    keep = Untouched(ckpt, overlay_set)
    res = run(*_argv(command, extra, tmp_path, ckpt, overlay_set))
    one_line_error(res, text)
    assert not (tmp_path / "out").exists()
    keep.check()


#: Output paths: a file, under a file, equal to an input.
@pytest.mark.parametrize("command", ["carpark", "overlay-set", "evaluate", "preview"])
@pytest.mark.parametrize("where", ["a-file", "under-a-file"])
def test_unusable_outputs_are_one_line(
    command: str, where: str, ckpt: Path, overlay_set: Path, tmp_path: Path
) -> None:
    file = tmp_path / "mine.txt"
    file.write_text("keep me")
    out = file if where == "a-file" else file / "sub"
    if command == "carpark":
        argv: list = [*CARPARK, "--out", out]
    elif command == "overlay-set":
        argv = _overlay_set_args(write_coco(tmp_path / "coco"), out)
    elif command == "evaluate":
        argv = ["evaluate", "--ckpt", ckpt, "--overlay-set", overlay_set, "--out", out]
    else:
        out = out if where == "under-a-file" else tmp_path
        argv = ["data", "preview", "--config", "experiments/tiny_blind", "--out", out]
    res = run(*argv)
    one_line_error(res, out)
    assert file.read_text() == "keep me"


def test_evaluate_out_equal_to_the_overlay_set_is_refused(ckpt: Path, overlay_set: Path) -> None:
    keep = Untouched(overlay_set)
    res = run("evaluate", "--ckpt", ckpt, "--overlay-set", overlay_set, "--out", overlay_set)
    one_line_error(res, "--out", "input")
    keep.check()


def _evaluate(ckpt: Path, overlay: Path, out: Path, *extra: str):
    return run(
        "evaluate", "--ckpt", ckpt, "--overlay-set", overlay, "--out", out, "--no-progress", *extra
    )


def test_evaluate_refuses_earlier_results_unless_overwrite(
    ckpt: Path, overlay_set: Path, tmp_path: Path
) -> None:
    out = tmp_path / "res"
    assert _evaluate(ckpt, overlay_set, out).code == 0
    (out / "notes.txt").write_text("my notes")
    keep = Untouched(out)
    one_line_error(_evaluate(ckpt, overlay_set, out), out, "--overwrite")
    keep.check()
    assert _evaluate(ckpt, overlay_set, out, "--overwrite").code == 0
    assert (out / "notes.txt").read_text() == "my notes"
    assert json.loads((out / "metrics.json").read_text())["classes"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp folders


def test_an_interrupted_evaluate_leaves_the_old_results(
    ckpt: Path, overlay_set: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "res"
    assert _evaluate(ckpt, overlay_set, out).code == 0
    keep = Untouched(out)
    import blindkit.evaluation.runner as runner

    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "write_report", stop)  # after metrics.json and the grids
    res = _evaluate(ckpt, overlay_set, out, "--overwrite")
    assert res.code == 130 and "Traceback" not in res.err
    keep.check()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_carpark_refuses_an_existing_run_unless_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "cp"
    assert run(*CARPARK, "--out", out).code == 0
    keep = Untouched(out)
    one_line_error(run(*CARPARK, "--out", out), out / "D1T1", "--overwrite")
    keep.check()
    assert run(*CARPARK, "--out", out, "--overwrite").code == 0
    assert sorted(p.name for p in out.iterdir()) == ["D1T1", "carpark.json"]


def test_an_interrupted_carpark_run_leaves_the_old_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "cp"
    assert run(*CARPARK, "--out", out).code == 0
    keep = Untouched(out)
    import blindkit.sim.carpark.writer as writer

    calls = []

    def stop_after_two(path, image):
        calls.append(path)
        if len(calls) > 2:
            raise KeyboardInterrupt
        return original(path, image)

    original = writer.write_rgb
    monkeypatch.setattr(writer, "write_rgb", stop_after_two)
    res = run(*CARPARK, "--out", out, "--overwrite")
    assert res.code == 130 and "Traceback" not in res.err
    keep.check()
    assert sorted(p.name for p in out.iterdir()) == ["D1T1", "carpark.json"]


def test_overlay_set_refuses_an_existing_set_unless_overwrite(tmp_path: Path) -> None:
    coco = write_coco(tmp_path / "coco")
    out = tmp_path / "set"
    assert run(*_overlay_set_args(coco, out)).code == 0
    keep = Untouched(out, coco)
    one_line_error(run(*_overlay_set_args(coco, out)), "manifest.json")
    keep.check()


def test_verbose_shows_what_is_behind_the_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"not a checkpoint")
    argv = ["remove", tmp_path / "x.png", "--ckpt", bad, "--out", tmp_path / "o"]
    (tmp_path / "x.png").write_bytes(b"")
    quiet = run(*argv)
    assert "Traceback" not in quiet.err
    loud = run(
        "--verbose", "evaluate", "--ckpt", bad, "--overlay-set", tmp_path, "--out", tmp_path / "o"
    )
    assert loud.code == 2 and "Traceback" in loud.err
    assert loud.err.strip().splitlines()[-1].startswith("blindkit evaluate: error: ")
