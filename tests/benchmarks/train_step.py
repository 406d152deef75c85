"""Training-step throughput: non-blind images/s vs blinding pairs/s, fp32 vs bf16-mixed.

Prints one JSON line. A "step" is forward, backward and an Adam update of the default
VQVAE2 (128 channels, 512 codes) at 128 px, batch 16 (16 images for VQVAETask, 16 pairs =
32 images in one batched pass for BlindTask). Medians over timed steps after warm-up; both
tasks and both precisions are measured in the same run, interleaved, so load on a shared
machine affects them alike.

``--bf16 auto`` (the default) measures bf16-mixed only where the CPU computes in bf16
(:func:`blindkit.precision.native_bf16`: AMX or AVX512-BF16); elsewhere its keys are ``null``
(an emulated bf16 step is 14-22x slower than fp32). ``--bf16 on`` measures it anyway.

``--allocator retain`` (the default) keeps freed memory in the process as ``blindkit``'s
training does (:func:`blindkit.allocator.retain_freed_memory`); ``system`` leaves glibc's
defaults, under which the pair step page-faults on every step. The minor page faults per
step are printed for both tasks.

Usage: python tests/benchmarks/train_step.py [--steps 6] [--size 128] [--batch 16]
[--bf16 auto|on|off] [--allocator retain|system]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import time

import torch

from blindkit.allocator import retain_freed_memory
from blindkit.data import shape_pairs
from blindkit.models import VQVAE2
from blindkit.precision import native_bf16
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
    p.add_argument("--bf16", choices=("auto", "on", "off"), default="auto")
    p.add_argument("--allocator", choices=("retain", "system"), default="retain")
    args = p.parse_args()
    retained = args.allocator == "retain" and retain_freed_memory()
    with_bf16 = args.bf16 == "on" or (args.bf16 == "auto" and native_bf16("cpu"))
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    pairs = _batch(args.batch, args.size)
    images = {"image": pairs["image"]}
    runs = {}
    for prec in ("fp32", "bf16") if with_bf16 else ("fp32",):
        bf16 = prec == "bf16"
        runs[("image", prec)] = _step_fn(VQVAETask(VQVAE2()).train(), images, bf16)
        runs[("pair", prec)] = _step_fn(BlindTask(VQVAE2()).train(), pairs, bf16)
    times: dict[tuple[str, str], list[float]] = {k: [] for k in runs}
    faults: dict[tuple[str, str], list[int]] = {k: [] for k in runs}
    for _ in range(args.warmup):
        for fn in runs.values():
            fn()
    for _ in range(args.steps):  # interleaved: the same load hits every variant
        for key, fn in runs.items():
            f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            t0 = time.perf_counter()
            fn()
            times[key].append(time.perf_counter() - t0)
            faults[key].append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
    med = {k: statistics.median(v) for k, v in times.items()}
    b = args.batch

    def ratio(num: float, key: tuple[str, str], nd: int = 3) -> float | None:
        return round(num / med[key], nd) if key in med else None

    out = {
        "image_per_s_fp32": ratio(b, ("image", "fp32"), 2),
        "pairs_per_s_fp32": ratio(b, ("pair", "fp32"), 2),
        "image_per_s_bf16": ratio(b, ("image", "bf16"), 2),
        "pairs_per_s_bf16": ratio(b, ("pair", "bf16"), 2),
        "pair_over_image": ratio(med[("pair", "fp32")], ("image", "fp32")),
        "pair_over_image_bf16": ratio(med.get(("pair", "bf16"), 0.0), ("image", "bf16")),
        "bf16_speedup": ratio(med[("pair", "fp32")], ("pair", "bf16")),
        "bf16_speedup_image": ratio(med[("image", "fp32")], ("image", "bf16")),
        "page_faults_per_step_image": int(statistics.median(faults[("image", "fp32")])),
        "page_faults_per_step_pair": int(statistics.median(faults[("pair", "fp32")])),
        "allocator": "retain" if retained else "system",
        "bf16": "measured" if with_bf16 else "skipped: this CPU emulates bf16",
        "size": args.size,
        "batch": b,
        "steps": args.steps,
        "torch_threads": torch.get_num_threads(),
        "cpu": f"{platform.machine()} x{os.cpu_count()}",
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
