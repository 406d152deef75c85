"""The whole ``blindkit experiment carpark`` chain runs at its smallest size."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import replace

import pytest

from blindkit.experiments.carpark import PRESETS, Preset, run_experiment
from blindkit.experiments.carpark_stats import mean_sd


def test_smoke_chain_two_seeds_writes_every_table(tmp_path):
    doc = run_experiment(tmp_path, replace(PRESETS["smoke"], seeds=2), seed=1)
    for table, cols in (
        ("table1", ["training", "D1T1", "D1T2", "D1T3", "D2T1"]),
        ("table2", ["left", "right", "centre"]),
        ("table_d1t3", ["left", "right", "centre"]),
        ("table3", ["left", "right", "centre"]),
    ):
        for model in ("posenet", "nonblind", "blind"):
            assert all(math.isfinite(doc["results"][table][model][c]) for c in cols)
            for c in cols:  # the reported cell is the mean and sd of the two seeds
                vals = [s[table][model][c] for s in doc["per_seed"]]
                assert doc["results"][table][model][c] == pytest.approx(mean_sd(vals)[0])
                assert doc["spread"][table][model][c] == pytest.approx(mean_sd(vals)[1])
    for model in ("posenet", "nonblind", "blind"):
        for cam in ("left", "right", "centre"):
            assert doc["results"]["sensitivity"][model][cam]["median_t"] >= 0
    assert doc["seeds"] == [1, 2] and len(doc["per_seed"]) == 2
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["target"].keys() == {"table1", "table2", "table_d1t3", "table3"}
    md = (tmp_path / "results.md").read_text()
    assert md.startswith("# Car-park localisation") and "Car sensitivity" in md and " ± " in md
    assert all((tmp_path / p).is_file() for p in saved["plots"])
    assert (tmp_path / "encoders" / "blind.ckpt").is_file()
    assert (tmp_path / "encoders" / "seed2" / "nonblind.ckpt").is_file()
    runs = json.loads((tmp_path / "data" / "crossrun" / "carpark.json").read_text())["runs"]
    assert runs["D1T3"]["churn"] == 1.0 and runs["D1T3"]["route"] == "D1T1"
    # --reuse keeps data and encoders and renders only what is missing.
    shutil.rmtree(tmp_path / "data" / "crossrun" / "D1T3")
    again = run_experiment(tmp_path, PRESETS["smoke"], seed=1, reuse=True)
    assert {"data", "encoder_blind", "encoder_nonblind"} <= set(again["reused"])
    assert (tmp_path / "data" / "crossrun" / "D1T3" / "centre" / "poses.csv").is_file()
    assert again["results"]["table2"] == doc["per_seed"][0]["table2"]  # seed 1 reproduced
    assert again["spread"] is None
    # The residual heads reach every head of the chain; PoseNet is untouched by the choice.
    res = run_experiment(tmp_path, replace(PRESETS["smoke"], head="residual"), seed=1, reuse=True)
    for table in ("table1", "table2"):
        assert res["results"][table]["posenet"] == again["results"][table]["posenet"]
        assert res["results"][table]["blind"] != again["results"][table]["blind"]
    assert res["preset"]["head"] == "residual"


def test_presets_are_keyword_named_and_small_keeps_its_sizes():
    small = PRESETS["small"]
    assert (small.size, small.vq_steps, small.head_epochs_run, small.posenet_epochs_run) == (
        64,
        900,
        100,
        100,
    )
    assert small.seeds == 1 and small.floors == 6
    assert small.pose_augment and small.storey_weight == 10.0  # what localises (issue 10)
    assert small.head == "residual" and PRESETS["paper"].head == "conv"
    with pytest.raises(ValueError, match="seeds"):
        replace(small, seeds=0)
    with pytest.raises(ValueError, match="preset small: head must be one of conv, residual"):
        replace(small, head="mlp")
    assert isinstance(small, Preset)
