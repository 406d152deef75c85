"""The main job, end to end at the ``tiny`` preset: data, two trainings, overlay set, report."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import yaml

from blindkit.checkpoint import load_vqvae
from blindkit.cli.experiment_quickstart import main
from blindkit.data import OverlaySet
from blindkit.data.io import read_image
from blindkit.evaluation import METRICS_SCHEMA, validate
from blindkit.experiments.quickstart_report import print_headline


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    out = tmp_path_factory.mktemp("quickstart") / "qs"
    torch.manual_seed(0)
    code = main(["--preset", "tiny", "--out", str(out)])
    return {"out": out, "code": code}


def test_writes_a_report_and_metrics_that_validate(run, capsys) -> None:
    out: Path = run["out"]  # type: ignore[assignment]
    assert run["code"] == 0
    for folder in (out, out / "rendered"):
        metrics = json.loads((folder / "metrics.json").read_text())
        validate(metrics, METRICS_SCHEMA)
        assert list(metrics["classes"]) == ["car"]
        assert metrics["baseline_checkpoint"] is not None  # the non-blind row is there
        assert (folder / "grid_car.png").is_file()
    report = (out / "report.md").read_text()
    assert report.startswith("# blindkit quickstart")
    assert "## Blindness report on the overlay set" in report
    assert "Non-blind VQ-VAE *(No Mask)*" in report and "OpenCV Telea *(Mask)*" in report


def test_headline_is_what_metrics_json_holds(run) -> None:
    out: Path = run["out"]  # type: ignore[assignment]
    summary = json.loads((out / "quickstart.json").read_text())
    car = json.loads((out / "metrics.json").read_text())["classes"]["car"]
    h = summary["headline"]
    assert h["psnr_blind"] == car["images"]["model"]["inside"]["psnr"]
    assert h["psnr_telea"] == car["images"]["telea"]["inside"]["psnr"]
    assert h["psnr_nonblind"] == car["images"]["vqvae_baseline"]["inside"]["psnr"]
    assert h["psnr_reference"] == car["images"]["telea_vqvae"]["inside"]["psnr"]
    assert h["psnr_outside_blind"] == car["images"]["model"]["outside"]["psnr"]
    assert h["psnr_outside_nonblind"] == car["images"]["vqvae_baseline"]["outside"]["psnr"]
    assert h["blind_beats_telea"] == (h["psnr_blind"] > h["psnr_telea"])
    assert h["n_images"] == summary["overlay_set_images"] == 8
    report = (out / "report.md").read_text()
    assert f"{h['psnr_blind']:.2f}" in report and f"{h['psnr_telea']:.2f}" in report
    assert f"| {h['psnr_reference']:.2f} |" in report


def test_printed_summary_has_the_outside_m_figure(run, capsys) -> None:
    """The figures a user reads first include what blinding costs outside M (issue 29)."""
    out: Path = run["out"]  # type: ignore[assignment]
    summary = json.loads((out / "quickstart.json").read_text())
    print_headline(summary, out)
    text = capsys.readouterr().out
    h = summary["headline"]
    diff = h["psnr_outside_blind"] - h["psnr_outside_nonblind"]
    line = f"outside M: blind {h['psnr_outside_blind']:.2f}, non-blind"
    assert line in text and f"{diff:+.2f} against the non-blind" in text
    assert text.count("outside M:") == 2  # the overlay set and the rendered pairs


def test_trains_through_the_recipe_on_coco_data_and_identically(run) -> None:
    out: Path = run["out"]  # type: ignore[assignment]
    (blind_cfg,) = (out / "train" / "blind").rglob("config.yaml")
    (nonblind_cfg,) = (out / "train" / "nonblind").rglob("config.yaml")
    blind, nonblind = (
        yaml.safe_load(blind_cfg.read_text()),
        yaml.safe_load(nonblind_cfg.read_text()),
    )
    assert blind["model"]["class_path"] == "blindkit.tasks.blind.BlindTask"
    assert nonblind["model"]["class_path"] == "blindkit.tasks.vqvae.VQVAETask"
    (src,) = blind["data"]["init_args"]["sources"]
    assert src["class_path"] == "blindkit.data.coco.CocoInstances"
    assert Path(src["init_args"]["annotation_file"]) == out / "data/train/pretrain/instances.json"
    assert blind["data"] == nonblind["data"]
    blind["trainer"].pop("default_root_dir")
    assert nonblind["trainer"].pop("default_root_dir").endswith("nonblind")
    assert blind["trainer"] == nonblind["trainer"] and blind["seed_everything"] == 0
    summary = json.loads((out / "quickstart.json").read_text())
    assert summary["steps"] == {"blind": 4, "nonblind": 4}  # the last step is what is kept
    nets = {k: load_vqvae(v).config for k, v in summary["checkpoints"].items()}
    assert nets["blind"] == nets["nonblind"] and nets["blind"]["channels"] == 16


def test_overlay_set_comes_from_the_held_out_split_only(run) -> None:
    out: Path = run["out"]  # type: ignore[assignment]
    ds = OverlaySet(out / "overlay_set")
    held = out / "data" / "heldout" / "pretrain"
    train = out / "data" / "train" / "pretrain"
    for i in range(len(ds)):
        key = ds.record(i)["image"]
        clean = ds[i]["image"]
        assert torch.equal((read_image(held / key) * 255).round(), (clean * 255).round()), key
        assert not torch.equal(read_image(train / key), read_image(held / key)), key


def test_second_run_reuses_the_data(run, capsys) -> None:
    out: Path = run["out"]  # type: ignore[assignment]
    before = (out / "data" / "train" / "pretrain" / "instances.json").stat().st_mtime_ns
    assert main(["--preset", "tiny", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "reusing the train split" in printed and "reusing the heldout split" in printed
    assert "reusing the overlay set" in printed
    assert (out / "data" / "train" / "pretrain" / "instances.json").stat().st_mtime_ns == before
    assert "PSNR inside M" in printed and str(out / "report.md") in printed


def test_unusable_out_is_one_line(tmp_path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["--preset", "tiny", "--out", str(blocker)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("blindkit experiment quickstart: error:")
    assert str(blocker) in err[0]


def test_an_interrupted_training_stops_the_chain(tmp_path, capsys, monkeypatch) -> None:
    import blindkit.experiments.quickstart as qs

    def stopped_early(name, recipes, overrides, root, log):  # what a SIGTERM-ed fit leaves
        return root / "epoch=0-step=1.ckpt", 1

    monkeypatch.setattr(qs, "fit", stopped_early)
    assert main(["--preset", "tiny", "--out", str(tmp_path / "qs")]) == 2
    err = capsys.readouterr().err
    assert "the blind training stopped at step 1 of 4" in err
    assert not (tmp_path / "qs" / "report.md").exists()
