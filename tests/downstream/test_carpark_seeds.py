"""Seeds of the car-park experiment: mean and sd per cell against hand computations, the 'ahead' rule."""

from __future__ import annotations

import json
import math

import pytest

from blindkit.experiments.carpark_report import ahead_rows, target_check, write_report
from blindkit.experiments.carpark_stats import aggregate, ahead, mean_sd


def test_mean_and_sample_sd_by_hand():
    # mean 4, squared deviations 4 + 0 + 4 = 8, / (3 - 1) = 4, sd 2.
    assert mean_sd([2.0, 4.0, 6.0]) == (4.0, 2.0)
    m, sd = mean_sd([1.0, 2.0])  # mean 1.5, ((0.5^2) * 2) / 1 = 0.5
    assert m == 1.5 and sd == pytest.approx(math.sqrt(0.5))
    assert mean_sd([3.0]) == (3.0, None)  # one seed: no spread
    with pytest.raises(ValueError):
        mean_sd([])


def test_aggregate_walks_nested_cells():
    per_seed = [
        {"table2": {"blind": {"left": 1.0}}, "sensitivity": {"blind": {"left": {"median_t": 0.1}}}},
        {"table2": {"blind": {"left": 3.0}}, "sensitivity": {"blind": {"left": {"median_t": 0.3}}}},
    ]
    mean, sd = aggregate(per_seed)
    assert mean["table2"]["blind"]["left"] == 2.0
    assert sd["table2"]["blind"]["left"] == pytest.approx(math.sqrt(2.0))
    assert mean["sensitivity"]["blind"]["left"]["median_t"] == pytest.approx(0.2)
    with pytest.raises(ValueError, match="table2/blind"):
        aggregate([per_seed[0], {"table2": {"blind": {"right": 1.0}}, "sensitivity": {}}])


def test_ahead_only_beyond_the_spread():
    means = {"posenet": 3.0, "nonblind": 2.0, "blind": 1.0}
    assert ahead(means, {"posenet": 0.1, "nonblind": 0.4, "blind": 0.5}) == "blind"  # 1.0 > 0.9
    assert ahead(means, {"posenet": 0.1, "nonblind": 0.5, "blind": 0.5}) is None  # 1.0 = 1.0
    assert ahead(means, {"posenet": 0.0, "nonblind": 0.6, "blind": 0.6}) is None
    assert ahead(means, None) is None  # one seed
    assert ahead(means, {"posenet": 0.1, "nonblind": None, "blind": 0.1}) is None
    assert ahead({"blind": 1.0}, {"blind": 0.0}) is None


def _results(blind: float, nonblind: float, posenet: float) -> dict:
    def table(cols, v):
        return {c: v for c in cols}

    cams = ["left", "right", "centre"]
    out: dict = {"rotation": {}, "crossrun_detail": {}, "sensitivity": {}}
    for model, v in (("posenet", posenet), ("nonblind", nonblind), ("blind", blind)):
        out.setdefault("table1", {})[model] = table(["training", "D1T1", "D1T2", "D1T3", "D2T1"], v)
        for t in ("table2", "table_d1t3", "table3"):
            out.setdefault(t, {})[model] = table(cams, v)
        out["sensitivity"][model] = {
            c: {"median_t": v / 10, "median_t2d": v / 10, "median_rot": v} for c in cams
        }
    return out


def test_report_marks_and_states_the_rule(tmp_path):
    per_seed = [_results(1.0, 2.0, 3.0), _results(1.2, 2.2, 3.4)]
    mean, sd = aggregate(per_seed)
    # blind 1.1 +- 0.141, nonblind 2.1 +- 0.141: gap 1.0 > 0.28, blind ahead everywhere.
    lead = ahead_rows(mean, sd)
    assert lead["table2"]["left"] == "blind" and lead["sensitivity"]["centre"] == "blind"
    check = target_check(mean, spread=sd)
    assert check["table_d1t3"]["right"]["beyond_spread"] and check["table1"]["D1T3"]["met"]
    meta = {
        "preset": {"name": "unit"},
        "seed": 0,
        "seeds": [0, 1],
        "date": "today",
        "machine": "cpu",
        "timings_s": {"total": 1.0},
        "reused": [],
    }
    doc = write_report(tmp_path, mean, {}, meta, spread=sd, per_seed=per_seed)
    md = (tmp_path / "results.md").read_text()
    assert "| Car-blind VQ-VAE + head | **1.10** ± 0.14 (0.99) |" in md
    assert "| Non-blind VQ-VAE + head | 2.10 ± 0.14 (—) |" in md
    assert "exceeds the sum of the two rows' standard deviations" in md
    assert doc["sensitivity_ratio"]["left"] == pytest.approx(1.1 / 2.1)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["per_seed"] == per_seed and saved["spread"]["table3"]["blind"]["left"] > 0


def test_one_seed_marks_no_row(tmp_path):
    res = _results(1.0, 2.0, 3.0)
    assert all(v is None for t in ahead_rows(res, None).values() for v in t.values())
    assert not target_check(res)["table2"]["left"]["beyond_spread"]
