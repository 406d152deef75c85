"""The whole ``blindkit experiment carpark`` chain runs at its smallest size."""

from __future__ import annotations

import json
import math

from blindkit.experiments.carpark import PRESETS, run_experiment


def test_smoke_chain_writes_every_table(tmp_path):
    doc = run_experiment(tmp_path, PRESETS["smoke"], seed=1)
    for table, cols in (
        ("table1", ["training", "D1T1", "D1T2", "D2T1"]),
        ("table2", ["left", "right", "centre"]),
        ("table3", ["left", "right", "centre"]),
    ):
        for model in ("posenet", "nonblind", "blind"):
            assert all(math.isfinite(doc["results"][table][model][c]) for c in cols)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["target"].keys() == {"table1", "table2", "table3"}
    assert (tmp_path / "results.md").read_text().startswith("# Car-park localisation")
    assert all((tmp_path / p).is_file() for p in saved["plots"])
    assert (tmp_path / "encoders" / "blind.ckpt").is_file()
