"""Seeds of the car-park experiment: mean and sd per cell against hand computations, the 'ahead'
rule, and pooling finished runs (``--merge``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from blindkit.cli.experiment_carpark import main as carpark_main
from blindkit.experiments.carpark_merge import merge_runs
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


def _run(folder: Path, seed: int, per_seed: list[dict], **preset: object) -> Path:
    meta = {
        "preset": {"name": "unit", "size": 64, "seeds": len(per_seed), **preset},
        "seed": seed,
        "seeds": [seed + k for k in range(len(per_seed))],
        "date": "today",
        "machine": "cpu",
        "timings_s": {"total": 100.0 * (seed + 1)},
        "reused": [],
    }
    folder.mkdir(parents=True)
    write_report(folder, per_seed[0], {}, meta, spread=None, per_seed=per_seed)
    return folder


def test_pooled_cells_are_mean_and_sd_over_every_seed_of_every_run(tmp_path: Path) -> None:
    a = _run(tmp_path / "a", 0, [_results(1.0, 2.0, 3.0)])
    b = _run(tmp_path / "b", 5, [_results(2.0, 2.5, 3.5), _results(3.0, 3.0, 4.0)])
    doc = merge_runs(tmp_path / "m", [a, b])
    # car-blind 1, 2, 3: mean 2, sd 1; non-blind 2, 2.5, 3: mean 2.5, sd 0.5.
    assert doc["results"]["table2"]["blind"]["left"] == pytest.approx(2.0)
    assert doc["spread"]["table2"]["blind"]["left"] == pytest.approx(1.0)
    assert doc["spread"]["table3"]["nonblind"]["centre"] == pytest.approx(0.5)
    assert doc["sensitivity_ratio"]["left"] == pytest.approx(2.0 / 2.5)
    # blind 2 +- 1 against non-blind 2.5 +- 0.5: lower, not beyond the spread, 20 % below.
    cell = doc["target"]["table2"]["right"]
    assert cell["lowest"] and not cell["beyond_spread"] and cell["reduction"] == 0.2
    assert doc["seeds"] == [0, 5, 6] and doc["preset"]["seeds"] == 3
    assert doc["timings_s"]["total"] == 700.0  # 100 + 600
    assert [r["data_seed"] for r in doc["replicates"]] == [0, 5]
    saved = json.loads((tmp_path / "m" / "results.json").read_text())
    assert len(saved["per_seed"]) == 3
    md = (tmp_path / "m" / "results.md").read_text()
    assert "Pooled replicates, each on its own rendered data" in md
    assert "(data seed 5, training seeds 5, 6)" in md and "3 seeds in all" in md
    assert "| Car-blind VQ-VAE + head | 2.00 ± 1.00" in md
    assert math.isclose(float(md.split("total ")[1].split(" s")[0]), 700.0)


def test_merge_refuses_what_cannot_be_pooled(tmp_path: Path) -> None:
    a = _run(tmp_path / "a", 0, [_results(1.0, 2.0, 3.0)])
    b = _run(tmp_path / "b", 1, [_results(1.0, 2.0, 3.0)], size=128)
    with pytest.raises(ValueError, match=r"b/results.json: its preset differs .* in size"):
        merge_runs(tmp_path / "m", [a, b])
    with pytest.raises(ValueError, match=r"nope/results.json does not exist"):
        merge_runs(tmp_path / "m", [a, tmp_path / "nope"])
    with pytest.raises(ValueError, match="named twice"):
        merge_runs(tmp_path / "m", [a, tmp_path / "x" / ".." / "a"])
    with pytest.raises(ValueError, match="two or more"):
        merge_runs(tmp_path / "m", [a])
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "results.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"cannot read .*bad/results.json"):
        merge_runs(tmp_path / "m", [a, bad])
    assert not (tmp_path / "m").exists()  # nothing written on a refusal


def test_cli_merge_prints_the_report_and_errors_cleanly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = _run(tmp_path / "a", 0, [_results(1.0, 2.0, 3.0)])
    b = _run(tmp_path / "b", 1, [_results(1.5, 2.0, 3.0)])
    out = tmp_path / "m"
    assert carpark_main(["--merge", f"{a},{b}", "--out", str(out)]) == 0
    assert "Pooled replicates" in capsys.readouterr().out
    assert carpark_main(["--merge", f"{a},{tmp_path / 'c'}", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("blindkit experiment carpark: error:") and "c/results.json" in err
