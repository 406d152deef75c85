"""The figures are torchmetrics Metrics: batches, ranks and one big batch give the same figures.

The per-image figures are list states averaged with ``math.fsum``, so splitting the images into
batches or ranks changes nothing, to the last bit; the pose medians gather every frame.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import metric_cases as mc
import pytest
import torch
from torchmetrics.image import PeakSignalNoiseRatio

from blindkit.downstream.metrics import PoseErrorMetric, pose_errors
from blindkit.evaluation.metrics import PSNR_CAP_DB, MaskedPSNR, RegionMetrics, region_metrics

WORKER = Path(__file__).with_name("metric_ddp_worker.py")
ALL = list(range(len(mc.SIZES)))


def _one_batch(batches: list[tuple[torch.Tensor, ...]]) -> tuple[torch.Tensor, ...]:
    return tuple(torch.cat(parts) for parts in zip(*batches, strict=True))


def test_accumulating_over_batches_equals_one_big_batch() -> None:
    batches = mc.image_batches()
    acc, big = RegionMetrics(), RegionMetrics()
    for b in batches:
        acc.update(*b)
    big.update(*_one_batch(batches))
    assert acc.compute() == big.compute()  # exact: fsum over the same per-image figures
    means = acc.compute()
    assert means["inside"].n == 12 and means["inside"].skipped == 3
    # by hand: the mean of the per-image figures of the images that have a region
    pred, target, mask = _one_batch(batches)
    fig = region_metrics(pred, target, mask)["inside"]
    keep = fig["area"] >= 1
    assert means["inside"].psnr == pytest.approx(fig["psnr"][keep].double().mean().item())
    assert fig["psnr"].max().item() == pytest.approx(PSNR_CAP_DB)  # the exact match, capped
    psnr, psnr_big = MaskedPSNR("inside"), MaskedPSNR("inside")
    for b in batches:
        psnr.update(*b)
    psnr_big.update(pred, target, mask)
    assert float(psnr.compute()) == float(psnr_big.compute())
    assert float(psnr.compute()) == pytest.approx(means["inside"].psnr, rel=1e-6)
    assert psnr.skipped_images == 3


def test_pose_medians_over_batches_equal_the_whole_set() -> None:
    batches = mc.pose_batches()
    metric = PoseErrorMetric()
    for b in batches:
        metric.update(*b)
    assert metric.compute().summary() == pose_errors(*_one_batch(batches)).summary()
    assert metric.compute().summary()["n"] == sum(mc.SIZES)


def test_leakage_region_figures_do_not_depend_on_batching() -> None:
    encs = mc.encodings()
    acc = mc.metrics()["leakage"]
    for e in encs:
        acc.update(*e)
    big = mc.metrics()["leakage"]
    big.update(
        *(_cat_encodings([e[0] for e in encs]), _cat_encodings([e[1] for e in encs])),
        torch.cat([e[2] for e in encs]),
    )
    a, b = acc.compute(), big.compute()
    for key in ("latent_abs_diff", "identical_codes", "latent_abs_mean", "n_images", "skipped"):
        assert a[key] == b[key], key
    # the spread pairs neighbours within a batch: the shift ratio is a per-batching figure
    assert a["latent_shift_ratio"] is not None and b["latent_shift_ratio"] is not None


def _cat_encodings(encs: list[Any]) -> Any:
    def cat(fields: tuple[Any, ...]) -> Any:
        if isinstance(fields[0], torch.Tensor):
            return torch.cat(fields) if fields[0].ndim else fields[0]
        return type(fields[0])(*(cat(f) for f in zip(*fields, strict=True)))

    return cat(tuple(encs))


def _merged() -> dict[str, Any]:
    """Two simulated ranks' states merged with ``Metric.merge_state``."""
    ranks = [mc.feed(mc.metrics(), batches) for batches in mc.RANK_BATCHES]
    for name, metric in ranks[0].items():
        metric.merge_state(ranks[1][name])
    return mc.results(ranks[0])


def _assert_same(got: dict[str, Any], single: dict[str, Any]) -> None:
    assert got["regions"] == single["regions"]  # exact
    assert got["psnr_inside"] == single["psnr_inside"]
    assert got["probe_rows"] == single["probe_rows"]
    lg, ls = got["leakage"], single["leakage"]
    for key in ("latent_abs_diff", "identical_codes", "latent_abs_mean", "n_images", "skipped"):
        assert lg[key] == ls[key], key
    assert lg["latent_shift_ratio"] == pytest.approx(ls["latent_shift_ratio"], rel=1e-12)
    for key, value in single["pose"].items():
        assert got["pose"][key] == pytest.approx(value, rel=1e-12), key
    for key in ("median_t", "median_t2d", "median_rot", "n"):
        assert got["pose"][key] == single["pose"][key], key  # the same set of frames


def test_two_ranks_merged_give_the_single_process_figures() -> None:
    single = mc.results(mc.feed(mc.metrics(), ALL))
    _assert_same(_merged(), single)
    assert single["regions"]["inside"]["n"] == 12


def test_two_gloo_processes_give_the_single_process_figures(tmp_path: Path) -> None:
    out = tmp_path / "ddp.json"
    env = dict(os.environ, PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, str(WORKER), str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(out.read_text())
    single = json.loads(json.dumps(mc.results(mc.feed(mc.metrics(), ALL))))
    _assert_same(got, single)


def test_whole_image_psnr_is_torchmetrics_psnr_but_capped() -> None:
    """torchmetrics' per-image PSNR (``dim``) averaged over batches; it does not cap."""
    batches = mc.image_batches()
    ours, builtin = RegionMetrics(), PeakSignalNoiseRatio(data_range=1.0, dim=(1, 2, 3))
    for pred, target, mask in batches[1:]:  # no exact match here
        ours.update(pred, target, mask)
        builtin.update(pred, target)
    assert ours.compute()["whole"].psnr == pytest.approx(float(builtin.compute()), rel=1e-5)
    exact = torch.rand(1, 3, 8, 8)
    builtin.reset()
    builtin.update(exact, exact)
    assert math.isinf(float(builtin.compute()))
    capped = RegionMetrics()
    capped.update(exact, exact, torch.zeros(1, 1, 8, 8))
    assert capped.compute()["whole"].psnr == pytest.approx(PSNR_CAP_DB)
