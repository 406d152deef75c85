"""The blindness ablation harness end to end at the ``tiny`` preset (generated car-park data)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from blindkit.checkpoint import load_checkpoint
from blindkit.cli.experiment_blindness import main
from blindkit.experiments.blindness import VARIANTS
from blindkit.experiments.blindness_report import aggregate


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    out = tmp_path_factory.mktemp("blindness") / "b"
    torch.manual_seed(0)
    args = ["--preset", "tiny", "--out", str(out), "--datasets", "carpark"]
    code = main([*args, "--variants", "paper,shipped", "--seeds", "2"])
    return {"out": out, "code": code, "args": args}


def test_trains_scores_and_writes_every_row(run) -> None:
    out: Path = run["out"]  # type: ignore[assignment]
    assert run["code"] == 0
    doc = json.loads((out / "results.json").read_text())
    rows = doc["rows"]
    # 2 variants x 2 seeds x 2 evaluation sets (rendered pairs, pasted overlay set)
    assert len(rows) == 8
    assert {(r["eval_set"], r["variant"], r["seed"]) for r in rows} == {
        (e, v, s) for e in ("rendered", "pasted") for v in ("paper", "shipped") for s in (0, 1)
    }
    for r in rows:
        for key in ("psnr_inside", "psnr_outside", "telea_inside", "nonblind_outside"):
            assert isinstance(r[key], float), (key, r)
        assert 0.0 <= r["probe"] <= 1.0 and r["probe_n_test"] > 0
        # the spatial probe, on the same held-out pairs, for the blind and non-blind models
        assert 0.0 <= r["spatial_probe"] <= 1.0 and r["spatial_probe_n_test"] == r["probe_n_test"]
        lo, hi = r["spatial_probe_ci"]
        assert lo <= r["spatial_probe"] <= hi and 0.0 <= r["nonblind_spatial_probe"] <= 1.0
        assert 0.0 <= r["reference_spatial_probe"] <= 1.0
        assert r["shift_ratio"] is not None and r["shift_ratio"] >= 0
        # the reference: the non-blind model of the same seed fed Telea's inpainting
        assert isinstance(r["reference_inside"], float) and r["reference_shift_ratio"] >= 0
    agg = {(a["eval_set"], a["variant"]): a for a in doc["aggregate"]}
    assert agg[("pasted", "paper")]["n_seeds"] == 2
    md = (out / "results.md").read_text()
    assert md.startswith("# Blindness ablation") and "| carpark | pasted | `shipped` |" in md
    assert "Telea→non-blind in M" in md and "spatial probe % (non-blind; Telea→non-blind)" in md
    table = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert len({ln.count("|") for ln in table}) == 1  # header, delimiter and rows agree
    assert agg[("pasted", "paper")]["spatial_probe_ci_halfwidth"] > 0
    assert (out / "carpark_pasted.png").is_file() and (out / "carpark_rendered.png").is_file()


def test_variants_change_the_objective_and_seeds_change_the_run(run) -> None:
    out: Path = run["out"]  # type: ignore[assignment]
    hp = {
        name: load_checkpoint(next((out / "carpark" / "train" / f"{name}_s0").rglob("last.ckpt")))[
            "hyper_parameters"
        ]
        for name in ("paper", "shipped")
    }
    assert hp["paper"]["latent_loss"] == "l1" and hp["paper"]["overlay_area"] == "mask"
    assert hp["shipped"]["latent_loss"] == "code" and hp["shipped"]["omega_warmup"] == 0.25
    s0 = next((out / "carpark" / "train" / "paper_s0").rglob("last.ckpt"))
    s1 = next((out / "carpark" / "train" / "paper_s1").rglob("last.ckpt"))
    w0, w1 = (load_checkpoint(p)["state_dict"]["net.enc_b.net.0.weight"] for p in (s0, s1))
    assert not torch.equal(w0, w1)


def test_a_second_run_reuses_the_trainings(run, capsys) -> None:
    code = main([*run["args"], "--variants", "paper"])  # type: ignore[list-item]
    assert code == 0
    printed = capsys.readouterr().out
    assert "reusing paper (seed 0)" in printed and "training paper" not in printed
    # --no-train scores what exists and skips the rest, saying so
    out: Path = run["out"]  # type: ignore[assignment]
    code = main([*run["args"], "--variants", "paper,code", "--no-train"])  # type: ignore[list-item]
    assert code == 0
    assert "no finished run of code (seed 0)" in capsys.readouterr().out
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert {r["variant"] for r in rows} == {"paper"}


def test_aggregate_means_and_spreads_by_hand() -> None:
    rows = [
        {"dataset": "d", "eval_set": "e", "variant": "v", "psnr_inside": 10.0, "probe_ci": None},
        {"dataset": "d", "eval_set": "e", "variant": "v", "psnr_inside": 12.0, "probe_ci": None},
    ]
    (a,) = aggregate(rows)
    assert a["psnr_inside"] == 11.0 and a["psnr_inside_std"] == pytest.approx(2**0.5)
    assert a["psnr_outside"] is None and a["n_seeds"] == 2


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--variants", "nope"], "unknown variant 'nope'"),
        (["--datasets", "mars"], "unknown dataset 'mars'"),
        (["--seeds", "0"], "--seeds must be >= 1"),
        (["--datasets", "coco_person", "--coco-root", "/nonexistent"], "/nonexistent"),
    ],
)
def test_bad_arguments_are_one_line(argv, message, tmp_path, capsys) -> None:
    assert main(["--preset", "tiny", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_every_variant_names_only_blind_task_arguments() -> None:
    import inspect

    from blindkit.tasks import BlindTask

    params = set(inspect.signature(BlindTask).parameters)
    for name, (_, args) in VARIANTS.items():
        assert set(args) <= params, name


def test_removal_share_by_hand() -> None:
    from blindkit.experiments.blindness import removal_share

    assert removal_share(13.0, 12.0, 16.0) == pytest.approx(0.25)
    assert removal_share(16.0, 12.0, 16.0) == pytest.approx(1.0)
    assert removal_share(11.0, 12.0, 16.0) == pytest.approx(-0.25)  # worse than non-blind
    assert removal_share(13.0, 12.0, 12.0) is None  # the reference gains nothing
    assert removal_share(None, 12.0, 16.0) is None
