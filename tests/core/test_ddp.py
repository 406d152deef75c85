"""DDP on 2 CPU processes: every rank holds the same codebook, and the result matches one
process at the same global batch."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

WORKER = Path(__file__).with_name("ddp_worker.py")


def _run(out: Path, *args: str) -> dict[int, dict[str, torch.Tensor]]:
    env = dict(os.environ, PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1")
    env.pop("LOCAL_RANK", None)
    proc = subprocess.run([sys.executable, str(WORKER), str(out), *args], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {int(p.stem[4:]): torch.load(p, weights_only=True) for p in out.glob("rank*.pt")}


@pytest.mark.parametrize("task", ["blind"])
def test_ranks_hold_identical_codebooks(tmp_path, task):
    states = _run(tmp_path, "ddp", task, "kmeans")
    assert sorted(states) == [0, 1]
    for key in states[0]:
        if "quantize" in key:
            assert torch.equal(states[0][key], states[1][key]), key
    # The codebook moved (EMA updates and k-means init happened) and is shared.
    assert bool(states[0]["quantize_b.initialized"])


def test_ddp_matches_single_process_at_same_global_batch(tmp_path):
    ddp = _run(tmp_path / "ddp", "ddp", "vqvae", "random")[0]
    single = _run(tmp_path / "single", "single", "vqvae", "random")[0]
    diffs = []
    for key in ddp:
        a, b = ddp[key].float(), single[key].float()
        d = (a - b).abs().flatten()
        # Float noise of the all-reduced gradients and EMA sums, relative to the tensor's scale
        # (the EMA sums of a popular code add up thousands of vectors).
        assert d.max() <= 5e-3 * max(1.0, b.abs().max().item()), (key, d.max())
        if "cluster_size" in key:
            assert torch.equal(a, b), key  # every vector picked the same code
        diffs.append(d)
    all_d = torch.cat(diffs)
    assert all_d.median() < 1e-6 and (all_d > 1e-5).float().mean() < 0.05
