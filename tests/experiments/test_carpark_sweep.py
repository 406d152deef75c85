"""``blindkit experiment carpark --sweep``: the smoke preset end to end, tables, JSON and plot."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from blindkit.cli.experiment_carpark import main as carpark_main
from blindkit.experiments.carpark_merge import merge_runs
from blindkit.experiments.carpark_presets import PRESETS
from blindkit.experiments.carpark_sweep import SweepError, parse_levels, run_sweep

LEVELS = ("today", "busy", "full")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sweep")
    argv = ["--preset", "smoke_fast", "--sweep", ",".join(LEVELS), "--seeds", "2"]
    assert carpark_main([*argv, "--out", str(out), "--seed", "1"]) == 0
    return out


def test_one_table_per_level_with_the_reference_and_the_fractions(sweep: Path) -> None:
    md = (sweep / "report.md").read_text()
    assert re.findall(r"^### Level `([\w-]+)`", md, re.M) == list(LEVELS)
    for block in md.split("### Level ")[1:]:
        rows = [ln for ln in block.splitlines() if ln.startswith("| ") and "---" not in ln]
        labels = [r.split("|")[1].strip() for r in rows[1:]]
        assert labels[0] == "PoseNet" and labels[1:3] == [
            "Non-blind VQ-VAE + head",
            "Car-blind VQ-VAE + head",
        ]
        assert labels[3].startswith("Reference: non-blind VQ-VAE + head, cars inpainted")
        assert "D1T3 centre" in rows[0] and "D2T1 centre" in rows[0]
        assert " ± " in rows[1]  # two seeds: mean ± sd
        assert re.search(r"car pixels D1T2 \(training\) \d+\.\d %", block)
        assert re.search(r"changed D1T1/D1T3 \d+\.\d %", block)
    doc = json.loads((sweep / "sweep.json").read_text())
    assert list(doc["levels"]) == list(LEVELS) and doc["preset"]["name"] == "smoke_fast"
    for name, lv in doc["levels"].items():
        assert lv["distraction"]["name"] == name and lv["seeds"] == [1, 2]
        cell = lv["median_t"]["reference"]["centre"]["D2T1"]
        assert len(cell["seeds"]) == 2 and cell["sd"] is not None
        assert 0 < lv["fractions"]["car"]["centre"]["D1T2"] < 1
        assert "car sensitivity / nonblind" in lv["ratios"]["blind"]["centre"]
    busy, today = doc["levels"]["busy"]["fractions"], doc["levels"]["today"]["fractions"]
    assert busy["car"]["centre"]["D1T3"] > today["car"]["centre"]["D1T3"]  # more cars
    # Every level's own experiment report, with its table of the reference too.
    assert "Reference: non-blind" in (sweep / "full" / "results.md").read_text()


def test_plot_decodes_and_is_drawn(sweep: Path) -> None:
    img = cv2.imread(str(sweep / "sweep.png"))
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 400
    colours = {tuple(int(c) for c in px) for px in img.reshape(-1, 3)[::7]}
    assert len(colours) > 20 and (img < 128).mean() > 0.005  # lines and text, not blank
    green = (np.abs(img.astype(int) - (44, 160, 44)).sum(2) < 30).sum()  # car-blind's line
    assert green > 20


def test_finished_levels_are_reused_and_other_settings_refused(sweep: Path) -> None:
    p = replace(PRESETS["smoke_fast"], seeds=2)
    before = (sweep / "today" / "results.json").read_text()
    doc = run_sweep(sweep, p, parse_levels("today,full"), seed=1)
    assert doc["reused"] == ["today", "full"] and list(doc["levels"]) == ["today", "full"]
    assert (sweep / "today" / "results.json").read_text() == before  # nothing retrained
    with pytest.raises(
        SweepError, match=r"today/results.json: finished with another preset .*seeds"
    ):
        run_sweep(sweep, PRESETS["smoke_fast"], parse_levels("today"), seed=1)
    with pytest.raises(SweepError, match=r"finished with another seed"):
        run_sweep(sweep, p, parse_levels("today"), seed=5)


def test_levels_are_checked() -> None:
    assert [d.name for d in parse_levels(" today, full ")] == ["today", "full"]
    with pytest.raises(SweepError, match="unknown distraction level 'jam'"):
        parse_levels("today,jam")
    with pytest.raises(SweepError, match="'busy' is named twice"):
        parse_levels("busy,busy")
    with pytest.raises(SweepError, match="name one or more"):
        parse_levels(",")


def test_cli_sweep_errors_cleanly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--preset", "smoke_fast", "--out", str(tmp_path), "--sweep", "nope"]
    assert carpark_main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("blindkit experiment carpark: error: --sweep: unknown distraction level")
    assert carpark_main([*argv[:-1], "today", "--reuse"]) == 2
    assert "--sweep reuses finished levels" in capsys.readouterr().err


def test_merged_replicates_state_their_mean_fractions(sweep: Path, tmp_path: Path) -> None:
    doc = merge_runs(tmp_path, [sweep / "today", sweep / "busy"])
    a, b = (json.loads((sweep / n / "results.json").read_text())["fractions"] for n in LEVELS[:2])
    want = (a["car"]["centre"]["D1T3"] + b["car"]["centre"]["D1T3"]) / 2
    assert doc["fractions"]["car"]["centre"]["D1T3"] == pytest.approx(want)
    assert "changed D1T1/D1T3" in (tmp_path / "results.md").read_text()
