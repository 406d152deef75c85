"""Encoder inference speed: eager fp32 and bf16, and every export format, side by side.

Prints ONE JSON line. Images per second of the blind encoder ``x -> e``
(:class:`blindkit.models.LatentEncoder`) at 128 px, batch 1 and batch 32, each the median of
``--repeats`` timed repeats after warm-up, all measured in one run on the same weights:

* ``images_per_s_eager_fp32_b{1,32}``: PyTorch eager, float32;
* ``images_per_s_eager_bf16_b{1,32}``: PyTorch eager under ``torch.autocast("cpu", bfloat16)``
  (the nearest-code search stays fp32 inside the quantiser);
* ``images_per_s_onnx_b{1,32}``: ONNX Runtime (CPU provider) on the encoder exported by
  ``export_model(format="onnx")`` (the ``torch.export``-based exporter);
* ``images_per_s_pt2_b{1,32}``: the ``torch.export`` program (``format="pt2"``) loaded back
  with ``torch.export.load(...).module()``;
* ``images_per_s_torchscript_b{1,32}``: the TorchScript archive (``format="torchscript"``);
* ratios ``bf16_over_fp32_b{1,32}`` and ``{onnx,pt2,torchscript}_over_eager_b{1,32}``
  (speed ratios, > 1 means the first is faster; formats are compared with eager fp32).

Usage: ``python tests/benchmarks/inference.py [--channels 128] [--repeats 5] [--threads N]``.
The network is a ``VQVAE2`` of the given width (default: the library's default sizes) with
random weights; speed does not depend on the weights. On a shared machine, eager PyTorch with
several OpenMP threads collapses at batch 1 when another process holds a core (each small
parallel region waits for a descheduled thread); ``--threads 1`` measures without that cliff.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import torch


def _rate(fn: Callable[[], object], batch: int, calls: int) -> float:
    """Images per second over ``calls`` back-to-back calls."""
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return batch * calls / (time.perf_counter() - t0)


def main() -> None:
    """Run the benchmark and print one JSON line."""
    import onnxruntime as ort

    from blindkit.evaluation.export import export_model
    from blindkit.models import VQVAE2, LatentEncoder

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--channels", type=int, default=128)
    p.add_argument("--res-channels", type=int, default=32)
    p.add_argument("--embed-dim", type=int, default=64)
    p.add_argument("--num-codes", type=int, default=512)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument(
        "--threads", type=int, default=0, help="intra-op threads of torch and ORT (0: all cores)"
    )
    args = p.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)

    torch.manual_seed(0)
    net = VQVAE2(
        channels=args.channels,
        res_channels=args.res_channels,
        embed_dim=args.embed_dim,
        num_codes=args.num_codes,
        codebook_init="random",
    ).eval()
    enc = LatentEncoder(net).eval()
    inputs = {b: torch.rand(b, 3, args.size, args.size) for b in (1, 32)}
    calls = {1: 8, 32: 1}
    out: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit.load
        files = {
            fmt: export_model(net, Path(tmp) / f"encoder.{fmt}", fmt, "encoder", args.size)  # type: ignore[arg-type]
            for fmt in ("onnx", "pt2", "torchscript")
        }
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = torch.get_num_threads()
        # No busy-waiting between runs: spinning ORT threads would steal the cores from the
        # interleaved eager measurements.
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        sess = ort.InferenceSession(str(files["onnx"]), opts, providers=["CPUExecutionProvider"])
        pt2 = torch.export.load(files["pt2"]).module()
        script = torch.jit.load(str(files["torchscript"]))
        for b, x in inputs.items():

            @torch.no_grad()
            def fp32(x: torch.Tensor = x) -> object:
                return enc(x)

            @torch.no_grad()
            def bf16(x: torch.Tensor = x) -> object:
                with torch.autocast("cpu", dtype=torch.bfloat16):
                    return enc(x)

            feed = {"image": x.numpy()}

            def onnx(feed: dict[str, object] = feed) -> object:
                return sess.run(None, feed)

            @torch.no_grad()
            def program(x: torch.Tensor = x) -> object:
                return pt2(x)

            @torch.no_grad()
            def torchscript(x: torch.Tensor = x) -> object:
                return script(x)

            fns = {
                "eager_fp32": fp32,
                "eager_bf16": bf16,
                "onnx": onnx,
                "pt2": program,
                "torchscript": torchscript,
            }
            for fn in fns.values():  # warm-up: allocations, one-time kernel selection
                fn()
                fn()
            # Interleave them so that load on the shared machine hits them alike.
            rates: dict[str, list[float]] = {name: [] for name in fns}
            for _ in range(args.repeats):
                for name, fn in fns.items():
                    rates[name].append(_rate(fn, b, calls[b]))
            for name, vals in rates.items():
                out[f"images_per_s_{name}_b{b}"] = round(statistics.median(vals), 2)
    for b in (1, 32):
        fp = float(out[f"images_per_s_eager_fp32_b{b}"])  # type: ignore[arg-type]
        out[f"bf16_over_fp32_b{b}"] = round(float(out[f"images_per_s_eager_bf16_b{b}"]) / fp, 3)  # type: ignore[arg-type]
        for fmt in ("onnx", "pt2", "torchscript"):
            out[f"{fmt}_over_eager_b{b}"] = round(float(out[f"images_per_s_{fmt}_b{b}"]) / fp, 3)  # type: ignore[arg-type]
    out.update(
        size=args.size,
        net=net.config,
        repeats=args.repeats,
        threads=torch.get_num_threads(),
        torch=torch.__version__,
        onnxruntime=ort.__version__,
        machine=f"{platform.machine()} {os.cpu_count()} CPUs",
        loadavg=[round(v, 2) for v in os.getloadavg()],
        date=time.strftime("%Y-%m-%d"),
    )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
