"""Quantiser speed: blindkit's VectorQuantizerEMA vs vector-quantize-pytorch's VectorQuantize.

Forward + EMA update (training mode) of a 16x64x64x64 input (65,536 vectors of dim 64) with
512 codes, EMA decay 0.99, commitment 0.25, rotation trick off, both measured in one run,
interleaved, medians. Prints one JSON line with ``speedup_vs_vector_quantize_pytorch``.

vector-quantize-pytorch is not a blindkit dependency: run this in the benchmark environment
(``make bench`` builds ``.venv-bench`` with it installed from the registry).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import torch

from blindkit.models import VectorQuantizerEMA


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        import vector_quantize_pytorch
        from vector_quantize_pytorch import VectorQuantize
    except ImportError as exc:
        raise SystemExit(
            "this benchmark needs vector-quantize-pytorch: `make bench`, or "
            "`pip install vector-quantize-pytorch` in a separate environment"
        ) from exc
    torch.manual_seed(0)
    z = torch.randn(16, 64, 64, 64)
    ours = VectorQuantizerEMA(512, 64, decay=0.99, beta=0.25, init="random").train()
    theirs = VectorQuantize(
        dim=64,
        codebook_size=512,
        decay=0.99,
        commitment_weight=0.25,
        rotation_trick=False,
        accept_image_fmap=True,
        kmeans_init=False,
        threshold_ema_dead_code=0,
    ).train()

    def run_ours() -> None:
        ours(z)

    def run_theirs() -> None:
        theirs(z)

    fns = {"blindkit": run_ours, "vector_quantize_pytorch": run_theirs}
    times: dict[str, list[float]] = {k: [] for k in fns}
    with torch.no_grad():
        for fn in fns.values():
            fn()
        for _ in range(args.repeats):
            for k, fn in fns.items():
                t0 = time.perf_counter()
                fn()
                times[k].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(
        json.dumps(
            {
                "speedup_vs_vector_quantize_pytorch": round(
                    med["vector_quantize_pytorch"] / med["blindkit"], 2
                ),
                "blindkit_ms": round(1000 * med["blindkit"], 2),
                "vector_quantize_pytorch_ms": round(1000 * med["vector_quantize_pytorch"], 2),
                "vector_quantize_pytorch_version": vector_quantize_pytorch.__version__
                if hasattr(vector_quantize_pytorch, "__version__")
                else "unknown",
                "input": [16, 64, 64, 64],
                "codes": 512,
                "repeats": args.repeats,
                "torch_threads": torch.get_num_threads(),
                "cpu": f"{platform.machine()} x{os.cpu_count()}",
            }
        )
    )


if __name__ == "__main__":
    main()
