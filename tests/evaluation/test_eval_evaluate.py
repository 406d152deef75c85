from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path
from typing import Any

import cv2
import pytest
import torch

from blindkit.checkpoint import load_vqvae
from blindkit.cli import main as blindkit_main
from blindkit.data.overlay_set import OverlaySet
from blindkit.evaluation import METRICS_SCHEMA, EvaluationError, SchemaError, evaluate, validate

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def evaluated(
    tiny_ckpts: dict[str, Path], tiny_overlay_set: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[dict[str, Any], Path]:
    out = tmp_path_factory.mktemp("eval")
    metrics = evaluate(
        tiny_ckpts["blind"],
        tiny_overlay_set,
        baseline_ckpt=tiny_ckpts["vqvae"],
        out_dir=out,
        batch_size=4,
        progress=False,
    )
    return metrics, out


def test_metrics_json_validates_against_the_schema(evaluated: tuple[dict[str, Any], Path]) -> None:
    metrics, out = evaluated
    on_disk = json.loads((out / "metrics.json").read_text())
    validate(on_disk, METRICS_SCHEMA)
    assert on_disk == json.loads(json.dumps(metrics))
    assert set(on_disk["classes"]) == {"box", "disc"}
    assert set(on_disk["methods"]) == {
        "model",
        "vqvae_baseline",
        "identity",
        "telea",
        "navier_stokes",
        "telea_vqvae",
    }
    assert {k for k, m in on_disk["methods"].items() if m["uses_mask"]} == {
        "telea",
        "navier_stokes",
        "telea_vqvae",
    }
    assert on_disk["methods"]["telea_vqvae"]["kind"] == "reference"
    assert on_disk["data_range"] == [0.0, 1.0]
    assert set(on_disk["codebook"]) == {"model", "vqvae_baseline"}


def test_empty_mask_is_skipped_and_figures_are_the_hand_computed_ones(
    evaluated: tuple[dict[str, Any], Path], tiny_ckpts: dict[str, Path], tiny_overlay_set: Path
) -> None:
    metrics, _ = evaluated
    disc = metrics["classes"]["disc"]
    assert disc["n_images"] == 6
    assert disc["images"]["model"]["inside"]["skipped"] == 1  # sample 0 has an empty mask
    assert disc["images"]["model"]["inside"]["n"] == 5
    assert disc["images"]["model"]["whole"]["n"] == 6
    # Recompute the model's inside-M figures by hand from the files.
    net = load_vqvae(tiny_ckpts["blind"])
    ds = OverlaySet(tiny_overlay_set, class_name="disc")
    l1s, psnrs = [], []
    for item in ds:
        m = item["overlay_mask"]
        if m.sum() == 0:
            continue
        with torch.no_grad():
            recon = net(item["overlay"][None], update=False)[0].clamp(0, 1)
        err = (recon[0] - item["image"]).abs()
        l1s.append(float((err * m).sum() / (m.sum() * 3)))
        mse = float((err.pow(2) * m).sum() / (m.sum() * 3))
        psnrs.append(10 * math.log10(1 / mse))
    got = disc["images"]["model"]["inside"]
    assert got["l1"] == pytest.approx(sum(l1s) / len(l1s), rel=1e-5)
    assert got["psnr"] == pytest.approx(sum(psnrs) / len(psnrs), rel=1e-5)


def test_the_reference_is_the_baseline_fed_telea(
    evaluated: tuple[dict[str, Any], Path], tiny_ckpts: dict[str, Path], tiny_overlay_set: Path
) -> None:
    """``telea_vqvae`` is D(E(Telea(x_c', M))) of the non-blind net, against x_c, by hand."""
    from blindkit.evaluation.baselines import OpenCVInpainter
    from blindkit.evaluation.leakage import LatentLeakage

    metrics, _ = evaluated
    net = load_vqvae(tiny_ckpts["vqvae"]).eval()
    telea = OpenCVInpainter("telea", 3.0)
    ds = OverlaySet(tiny_overlay_set, class_name="box")
    psnrs, leak = [], LatentLeakage()
    for item in ds:
        m = item["overlay_mask"][None]
        if m.sum() == 0:
            continue
        with torch.no_grad():
            filled = telea(item["overlay"][None], m)
            recon, enc_r = net(filled, update=False)
            leak.update(net.encode(item["image"][None], update=False), enc_r, m)
        mse = float(((recon[0].clamp(0, 1) - item["image"]).pow(2) * m[0]).sum() / (m.sum() * 3))
        psnrs.append(10 * math.log10(1 / mse))
    box = metrics["classes"]["box"]
    got = box["images"]["telea_vqvae"]["inside"]["psnr"]
    assert got == pytest.approx(sum(psnrs) / len(psnrs), rel=1e-4)
    assert abs(got - box["images"]["telea"]["inside"]["psnr"]) > 0.1  # decoded, not Telea's
    ref = box["leakage"]["telea_vqvae"]
    assert ref["probe"]["n_test"] > 0
    # the shift ratio needs pairs of different images across batches, so compare the per-level
    # means of |e_c' - e_c| inside M, which are per image
    mine = leak.compute()["latent_abs_diff"]
    for level in ("top", "bottom"):
        assert ref["latent_abs_diff"][level]["inside"] == pytest.approx(
            mine[level]["inside"], rel=1e-4
        )


def test_no_reference_without_a_baseline_or_when_asked(
    tiny_ckpts: dict[str, Path], tiny_overlay_set: Path
) -> None:
    alone = evaluate(tiny_ckpts["blind"], tiny_overlay_set, batch_size=4, progress=False)
    off = evaluate(
        tiny_ckpts["blind"],
        tiny_overlay_set,
        baseline_ckpt=tiny_ckpts["vqvae"],
        batch_size=4,
        progress=False,
        reference=False,
        max_images=2,
        spatial_probe=False,
    )
    for m in (alone, off):
        assert "telea_vqvae" not in m["methods"]
        assert all("telea_vqvae" not in c["leakage"] for c in m["classes"].values())
    for c in off["classes"].values():  # asked not to: recorded as not run
        assert c["leakage"]["model"]["spatial_probe"]["accuracy"] is None
        assert "not run" in c["leakage"]["model"]["spatial_probe"]["note"]


def test_baseline_rows_behave(evaluated: tuple[dict[str, Any], Path]) -> None:
    metrics, _ = evaluated
    for c in metrics["classes"].values():
        ident, telea = c["images"]["identity"], c["images"]["telea"]
        assert ident["outside"]["psnr"] >= 50  # x_c' equals x_c outside M (PNG rounding aside)
        assert telea["inside"]["mse"] < ident["inside"]["mse"]  # inpainting used the mask
        s = c["summary"]
        assert s["model_minus_telea_psnr_db"] == pytest.approx(
            s["psnr_inside_model"] - s["psnr_inside_telea"]
        )
        for key in ("model", "vqvae_baseline"):
            probe = c["leakage"][key]["probe"]
            assert probe["n_test"] == 6 and probe["n_train"] == 6  # 6 pairs: 3 held out
            spatial = c["leakage"][key]["spatial_probe"]  # on the same held-out pairs
            assert spatial["n_test"] == 6 and spatial["n_train"] == 6
            assert spatial["features"] == "spatial" and spatial["accuracy"] is not None


def test_report_and_grids(evaluated: tuple[dict[str, Any], Path]) -> None:
    _, out = evaluated
    report = (out / "report.md").read_text()
    assert "| Class | Approach | L1 ↓ | MSE ↓ | PSNR (dB) ↑ |" in report
    assert "OpenCV Telea *(Mask)*" in report and "**Model *(No Mask)*" in report
    assert "Linear probe" in report and "Codebook health" in report
    assert "| box | Model | linear |" in report and "| box | Model | spatial |" in report
    for cls in ("box", "disc"):
        assert f"grid_{cls}.png" in report
        img = cv2.imread(str(out / f"grid_{cls}.png"))
        assert img is not None
        # 5 columns of 96 px tiles (32 px upscaled x3) with 2 px padding; box has 6 rows:
        # with a baseline the non-blind output stands between the model's and Telea's.
        assert img.shape[1] == 5 * (96 + 2) + 2
        tile = [img[2 : 2 + 96, 2 + c * 98 : 2 + c * 98 + 96].astype(int) for c in range(5)]
        assert abs(tile[2] - tile[3]).mean() > 0.5  # another network's output, not a copy
        assert abs(tile[3] - tile[4]).mean() > 0.5  # nor Telea's
    assert cv2.imread(str(out / "grid_box.png")).shape[0] == 6 * (96 + 2) + 2
    columns = next(ln for ln in report.splitlines() if ln.startswith("Columns: "))
    assert "model D(E(x_c')), no mask; non-blind VQ-VAE" in columns


def test_schema_validator_rejects_what_it_should(evaluated: tuple[dict[str, Any], Path]) -> None:
    metrics, _ = evaluated
    broken = copy.deepcopy(metrics)
    del broken["classes"]["box"]["images"]["telea"]["inside"]["psnr"]
    with pytest.raises(
        SchemaError, match=r"\$\.classes\.box\.images\.telea\.inside: missing required key 'psnr'"
    ):
        validate(broken)
    broken = copy.deepcopy(metrics)
    broken["classes"]["box"]["leakage"]["model"]["probe"]["accuracy"] = 1.5
    with pytest.raises(SchemaError, match="above the maximum"):
        validate(broken)
    broken = copy.deepcopy(metrics)
    broken["classes"]["box"]["leakage"]["model"]["spatial_probe"]["features"] = "mean-max"
    with pytest.raises(SchemaError, match=r"spatial_probe\.features: expected 'spatial'"):
        validate(broken)
    broken = copy.deepcopy(metrics)
    broken["classes"]["box"]["images"]["model"]["whole"]["mse"] = float("nan")
    with pytest.raises(SchemaError, match="not finite"):
        validate(broken)
    broken = copy.deepcopy(metrics)
    broken["extra"] = 1
    with pytest.raises(SchemaError, match="unexpected key 'extra'"):
        validate(broken)
    broken = copy.deepcopy(metrics)
    broken["methods"]["telea"]["uses_mask"] = "yes"
    with pytest.raises(SchemaError, match="expected boolean"):
        validate(broken)


def test_evaluate_cli_on_a_recipe(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    recipe = REPO / "recipes" / "experiments" / "tiny_blind.yaml"
    rc = blindkit_main(
        [
            "evaluate",
            "--ckpt",
            str(tiny_ckpts["blind"]),
            "--config",
            str(recipe),
            "--out",
            str(tmp_path),
            "--max-images",
            "6",
            "--no-progress",
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert "PSNR inside M" in printed
    assert re.search(r"probe accuracy: linear [\d.]+% \(95% CI [\d.]+-[\d.]+%\), spatial ", printed)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    validate(metrics)
    assert metrics["data"]["source"] == "recipe" and metrics["data"]["n_images"] == 6
    assert metrics["baseline_checkpoint"] is None and "vqvae_baseline" not in metrics["methods"]
    grid = cv2.imread(str(next(tmp_path.glob("grid_*.png"))))
    assert grid.shape[1] == 4 * (96 + 2) + 2  # no baseline: no non-blind column
    assert "non-blind" not in (tmp_path / "report.md").read_text().split("## Examples")[1]


def test_evaluate_errors_name_the_input(
    tiny_ckpts: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = blindkit_main(
        [
            "evaluate",
            "--ckpt",
            str(tiny_ckpts["blind"]),
            "--overlay-set",
            str(tmp_path / "no_set"),
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert rc == 2 and "no_set" in capsys.readouterr().err
    rc = blindkit_main(
        [
            "evaluate",
            "--ckpt",
            str(tmp_path / "gone.ckpt"),
            "--overlay-set",
            str(tmp_path),
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert rc == 2 and "gone.ckpt" in capsys.readouterr().err
    with pytest.raises(EvaluationError, match="exactly one"):
        evaluate(tiny_ckpts["blind"])


def test_the_inpainting_radius_is_recorded(
    tiny_ckpts: dict[str, Path], tiny_overlay_set: Path, tmp_path: Path
) -> None:
    """``--inpaint-radius`` moves the Telea/Navier-Stokes rows, so it is in metrics.json and the
    report beside them."""
    out = tmp_path / "eval"
    args = ["evaluate", "--ckpt", str(tiny_ckpts["blind"]), "--overlay-set", str(tiny_overlay_set)]
    assert blindkit_main([*args, "--out", str(out), "--inpaint-radius", "5"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["methods"]["telea"]["radius_px"] == 5.0
    assert metrics["methods"]["navier_stokes"]["radius_px"] == 5.0
    assert "radius_px" not in metrics["methods"]["model"]
    report = (out / "report.md").read_text()
    assert "Inpainting radius (`--inpaint-radius`): OpenCV Telea 5 px" in report


def test_evaluate_cli_prints_the_reference_and_can_leave_it_out(
    tiny_ckpts: dict[str, Path],
    tiny_overlay_set: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    base = [
        "evaluate",
        "--ckpt",
        str(tiny_ckpts["blind"]),
        "--baseline-ckpt",
        str(tiny_ckpts["vqvae"]),
        "--overlay-set",
        str(tiny_overlay_set),
        "--max-images",
        "3",
        "--no-progress",
    ]
    assert blindkit_main([*base, "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert out.count("reference (Telea, then the non-blind model)") == 2  # one line per class
    assert "latent shift ratio" in out
    report = (tmp_path / "a" / "report.md").read_text()
    assert "Telea (M), then non-blind VQ-VAE" in report
    assert blindkit_main([*base, "--out", str(tmp_path / "b"), "--no-reference"]) == 0
    assert "reference" not in capsys.readouterr().out
    metrics = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert "telea_vqvae" not in metrics["methods"]
