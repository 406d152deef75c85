from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest
import torch

from blindkit.cli import main as blindkit_main
from blindkit.data import OverlaySet
from blindkit.data.source import HeldOutSplit


def _recipe(tmp_path: Path, coco: Path, fraction: float = 0.6) -> Path:
    r = tmp_path / "data_recipe.yaml"
    r.write_text(
        f"""blindkit_recipe: 1
data:
  class_path: blind-pairs
  init_args:
    sources:
      - class_path: coco
        init_args:
          annotation_file: {coco / "annotations.json"}
          image_dir: {coco / "images"}
          min_area: 0
          min_visibility: 0
    class_set: {{class_path: car}}
    image_size: 32
    batch_size: 4
    natural_ratio: 0.5
    held_out: {{class_path: blindkit.data.source.HeldOutSplit, init_args: {{fraction: {fraction}, seed: 0}}}}
"""
    )
    return r


def test_overlay_set_from_annotations(coco_dir: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "set"

    def argv(dest: Path) -> list[str]:
        return [
            "data",
            "overlay-set",
            "--annotations",
            str(coco_dir / "annotations.json"),
            "--images",
            str(coco_dir / "images"),
            "--classes",
            "car",
            "--n",
            "5",
            "--seed",
            "3",
            "--out",
            str(dest),
            "--size",
            "32",
            "--held-out-fraction",
            "0.6",
            "--no-progress",
            "--min-area",
            "0",
            "--min-visibility",
            "0",
        ]

    assert blindkit_main(argv(out)) == 0
    assert "wrote 5 samples (car)" in capsys.readouterr().out
    ds = OverlaySet(out)
    assert len(ds) == 5 and ds.classes == ["car"] and ds.size == (32, 32)
    split = HeldOutSplit(0.6, 0)
    for i in range(5):
        rec = ds.record(i)
        assert split(rec["image"]) and all(split(o["image"]) for o in rec["objects"])
        assert len(rec["objects"]) == 1 and rec["objects"][0]["class_name"] == "car"
        item = ds[i]
        changed = (item["overlay"] - item["image"]).abs().amax(0) > 1.5 / 255
        assert not (changed & (item["overlay_mask"][0] == 0)).any()  # M covers every pasted pixel
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed"] == 3 and manifest["meta"]["held_out"]["fraction"] == 0.6
    # the same seed writes the same set
    out2 = tmp_path / "set2"
    assert blindkit_main(argv(out2)) == 0
    assert torch.equal(OverlaySet(out2)[4]["overlay"], ds[4]["overlay"])
    # written once
    assert blindkit_main(argv(out)) == 2
    assert "already exists" in capsys.readouterr().err


def test_overlay_set_from_recipe(coco_dir: Path, tmp_path: Path) -> None:
    recipe = _recipe(tmp_path, coco_dir)
    out = tmp_path / "rset"
    assert (
        blindkit_main(
            [
                "data",
                "overlay-set",
                "--config",
                str(recipe),
                "--n",
                "3",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    assert len(OverlaySet(out)) == 3


def test_overlay_set_errors(coco_dir: Path, tmp_path: Path, capsys) -> None:
    base = [
        "data",
        "overlay-set",
        "--annotations",
        str(coco_dir / "annotations.json"),
        "--images",
        str(coco_dir / "images"),
        "--out",
        str(tmp_path / "x"),
        "--no-progress",
    ]
    assert blindkit_main([*base, "--classes", "car", "--held-out-fraction", "0"]) == 2
    assert "held-out split" in capsys.readouterr().err
    assert blindkit_main([*base, "--classes", "zebra"]) == 2
    assert "'zebra' matches none of the categories: person (1), car (3)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        blindkit_main(["data", "overlay-set", "--out", str(tmp_path / "y")])
    assert "give --config RECIPE, or --annotations" in capsys.readouterr().err


def test_overlay_set_never_replaces_a_set_silently(coco_dir: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "set"
    args = [
        "data",
        "overlay-set",
        "--annotations",
        str(coco_dir / "annotations.json"),
        "--images",
        str(coco_dir / "images"),
        "--classes",
        "car",
        "--out",
        str(out),
        "--size",
        "32",
        "--held-out-fraction",
        "0.6",
        "--min-area",
        "0",
        "--min-visibility",
        "0",
        "--no-progress",
    ]
    assert blindkit_main([*args, "--n", "3"]) == 0
    manifest = (out / "manifest.json").read_bytes()
    # Refused before any data is read (a missing annotations file would be the error otherwise).
    missing = [
        a if a != str(coco_dir / "annotations.json") else str(tmp_path / "no.json") for a in args
    ]
    capsys.readouterr()
    assert blindkit_main([*missing, "--n", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "manifest.json already exists" in err[0], err
    assert (out / "manifest.json").read_bytes() == manifest
    assert blindkit_main([*args, "--n", "2", "--overwrite"]) == 0
    assert len(OverlaySet(out)) == 2 and len(list((out / "clean").iterdir())) == 2
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_preview_writes_grid(coco_dir: Path, tmp_path: Path, capsys) -> None:
    recipe = _recipe(tmp_path, coco_dir, fraction=0.0)
    out = tmp_path / "grid.png"
    assert (
        blindkit_main(["data", "preview", "--config", str(recipe), "--out", str(out), "--n", "3"])
        == 0
    )
    printed = capsys.readouterr().out
    assert "rows: x_c, x_c', M, natural" in printed and "class set 'car'" in printed
    grid = cv2.imread(str(out))
    assert grid.shape == (2 + 4 * 34, 2 + 3 * 34, 3)  # 4 rows x 3 columns of 32 px + padding


def test_preview_bad_recipe(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "blindkit_recipe: 1\ndata:\n  class_path: blind-pairs\n  init_args: {sources: [], class_set: {class_path: car}}\n"
    )
    assert (
        blindkit_main(["data", "preview", "--config", str(bad), "--out", str(tmp_path / "g.png")])
        == 2
    )
    assert "error" in capsys.readouterr().err
