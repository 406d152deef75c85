"""Training-step throughput: non-blind images/s vs blinding pairs/s, fp32 vs bf16-mixed.

Prints one JSON line. A "step" is forward, backward and an Adam update of the default
VQVAE2 (128 channels, 512 codes) at 128 px, batch 16 (16 images for VQVAETask, 16 pairs =
32 images in one batched pass for BlindTask). Medians over timed steps after warm-up; both
tasks and both precisions are measured in the same run, interleaved, so load on a shared
machine affects them alike.

Usage: python tests/benchmarks/train_step.py [--steps 6] [--size 128] [--batch 16]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import torch

from blindkit.data import shape_pairs
from blindkit.models import VQVAE2
from blindkit.tasks import BlindTask, VQVAETask


def _batch(n: int, size: int) -> dict[str, torch.Tensor]:
    return dict(shape_pairs(n, size, seed=0))


def _step_fn(task, batch, bf16: bool):
    opt = torch.optim.Adam(task.parameters(), lr=3e-4)

    def step() -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            terms = task.compute_losses(batch)[0]
        loss = terms.total if hasattr(terms, "total") else terms["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(task.parameters(), 1.0)
        opt.step()

    return step


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=6)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    pairs = _batch(args.batch, args.size)
    images = {"image": pairs["image"]}
    runs = {}
    for prec in ("fp32", "bf16"):
        bf16 = prec == "bf16"
        runs[("image", prec)] = _step_fn(VQVAETask(VQVAE2()).train(), images, bf16)
        runs[("pair", prec)] = _step_fn(BlindTask(VQVAE2()).train(), pairs, bf16)
    times: dict[tuple[str, str], list[float]] = {k: [] for k in runs}
    for _ in range(args.warmup):
        for fn in runs.values():
            fn()
    for _ in range(args.steps):  # interleaved: the same load hits every variant
        for key, fn in runs.items():
            t0 = time.perf_counter()
            fn()
            times[key].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    b = args.batch
    out = {
        "image_per_s_fp32": round(b / med[("image", "fp32")], 2),
        "pairs_per_s_fp32": round(b / med[("pair", "fp32")], 2),
        "image_per_s_bf16": round(b / med[("image", "bf16")], 2),
        "pairs_per_s_bf16": round(b / med[("pair", "bf16")], 2),
        "pair_over_image": round(med[("pair", "fp32")] / med[("image", "fp32")], 3),
        "pair_over_image_bf16": round(med[("pair", "bf16")] / med[("image", "bf16")], 3),
        "bf16_speedup": round(med[("pair", "fp32")] / med[("pair", "bf16")], 3),
        "bf16_speedup_image": round(med[("image", "fp32")] / med[("image", "bf16")], 3),
        "size": args.size,
        "batch": b,
        "steps": args.steps,
        "torch_threads": torch.get_num_threads(),
        "cpu": f"{platform.machine()} x{os.cpu_count()}",
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
