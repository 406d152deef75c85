"""``blindkit remove`` speed: batched vs one image at a time, side by side in one run.

Prints ONE JSON line. Images per second of :func:`blindkit.evaluation.remove_objects` (the
code path of ``blindkit remove`` after the checkpoint is loaded: reading, resizing, the
network, resizing back, PNG writing, the staging folder), each the median of ``--repeats``
interleaved runs over the same ``--n`` images, start-up (imports, checkpoint) excluded:

* ``one_at_a_time``: ``--batch-size 1 --workers 0 --precision 32``, the loop of earlier
  releases (read, decode, write, one image after the other);
* ``b1_workers``: ``--batch-size 1`` with the default workers (the pipeline, no batching);
* ``batched_fp32``: the default batch size and workers, float32;
* ``batched_bf16``: the same under bfloat16 autocast, measured only where the CPU computes in
  bf16 (``--bf16 auto``, the default; :func:`blindkit.precision.native_bf16`), elsewhere
  ``null`` with its PSNR keys (emulated bf16 is some 13x slower than fp32 and says nothing);
* ``batched_default``: ``blindkit remove``'s defaults;
* ratios ``*_over_one_at_a_time``; ``identical_files_fp32``: how many files
  ``batched_fp32`` wrote byte-identical to ``one_at_a_time``;
* ``psnr_bf16_vs_fp32_db_min`` / ``_median``: PSNR of the bf16 files against the fp32 ones;
* ``network_images_per_s_fp32_b1`` / ``_fp32_batched``: the network alone (channels-last, as
  the command runs it) on the same images already decoded, one per call and in batches of
  the default size, no reading, resizing or writing; ``bound_fp32_over_one_at_a_time`` and
  ``bound_fp32_batched_over_one_at_a_time`` divide them by ``one_at_a_time``: the most any
  overlap of reading and writing with the network could reach in float32, one image per call
  (what the command does, for identical files) and batched (files not identical).

The images are ``--n`` generated shape scenes at ``--size`` px (smooth backgrounds, as PNGs;
noise would make PNG writing the bottleneck), or the files of ``--images DIR``. The network
is a ``VQVAE2`` with ``--channels`` channels and random weights, or ``--ckpt``'s; speed does
not depend on the weights, the PSNR does (measure it on a trained checkpoint).

Usage: ``python tests/benchmarks/removal.py [--n 200] [--size 256] [--channels 64]
[--repeats 3] [--threads N] [--bf16 auto|on|off] [--ckpt CKPT --images DIR --work-size S]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

from blindkit.allocator import retain_freed_memory


def _scenes(root: Path, n: int, size: int) -> list[Path]:
    from blindkit.data import shape_pairs
    from blindkit.data.io import write_png

    overlay = shape_pairs(n, size, seed=0)["overlay"]
    return [write_png(root / f"scene{i:04d}.png", overlay[i]) for i in range(n)]


def _psnr(a: Path, b: Path) -> float:
    from blindkit.data.io import read_image

    mse = float((read_image(a) - read_image(b)).pow(2).mean())
    return 99.0 if mse == 0 else 10 * math.log10(1.0 / mse)


def _network_rates(
    net: Any, images: list[torch.Tensor], batch: int, repeats: int
) -> tuple[float, float]:
    """Images/s of the network alone in float32: one image per call, and in batches."""
    from blindkit.evaluation.removal import run_network

    by_size: dict[tuple[int, ...], list[torch.Tensor]] = {}
    for x in images:
        by_size.setdefault(tuple(x.shape), []).append(x)
    batches = [
        torch.stack(xs[i : i + batch]) for xs in by_size.values() for i in range(0, len(xs), batch)
    ]
    net.to(memory_format=torch.channels_last)  # as remove_objects runs it
    one: list[float] = []
    many: list[float] = []
    try:
        with torch.no_grad():
            for rep in range(repeats + 1):  # the first round warms up
                t0 = time.perf_counter()
                for x in images:
                    run_network(net, x[None], "32")
                t1 = time.perf_counter()
                for xb in batches:
                    run_network(net, xb, "32")
                t2 = time.perf_counter()
                if rep:
                    one.append(len(images) / (t1 - t0))
                    many.append(len(images) / (t2 - t1))
    finally:
        net.to(memory_format=torch.contiguous_format)
    return statistics.median(one), statistics.median(many)


def main() -> None:
    """Run the benchmark and print one JSON line."""
    from blindkit.cli.remove import DEFAULT_PRECISION, build_parser
    from blindkit.evaluation.removal import collect_images
    from blindkit.evaluation.removal_batch import PreparedImages, remove_objects
    from blindkit.models import VQVAE2
    from blindkit.precision import native_bf16

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=200)
    p.add_argument("--size", type=int, default=256, help="side of the generated images")
    p.add_argument("--channels", type=int, default=64)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: default)")
    p.add_argument("--ckpt", help="a checkpoint instead of random weights")
    p.add_argument("--images", help="a folder of images instead of generated scenes")
    p.add_argument(
        "--work-size", type=int, default=0, help="--size of remove (0: native, the default here)"
    )
    p.add_argument(
        "--allocator",
        choices=("retain", "system"),
        default="retain",
        help="retain: keep freed memory as blindkit commands do (blindkit.allocator)",
    )
    p.add_argument("--bf16", choices=("auto", "on", "off"), default="auto")
    args = p.parse_args()
    with_bf16 = args.bf16 == "on" or (args.bf16 == "auto" and native_bf16("cpu"))
    retained = args.allocator == "retain" and retain_freed_memory()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    defaults = build_parser().parse_args(["x", "--ckpt", "c", "--out", "o"])
    batch, workers = defaults.batch_size, defaults.workers

    if args.ckpt:
        from blindkit.checkpoint import load_vqvae

        net = load_vqvae(args.ckpt)
    else:
        torch.manual_seed(0)
        net = VQVAE2(channels=args.channels, codebook_init="random").eval()
    runs = {
        "one_at_a_time": dict(batch_size=1, workers=0, precision="32"),
        "b1_workers": dict(batch_size=1, workers=workers, precision="32"),
        "batched_fp32": dict(batch_size=batch, workers=workers, precision="32"),
    }
    if with_bf16:
        runs["batched_bf16"] = dict(batch_size=batch, workers=workers, precision="bf16")
    size = args.work_size or None
    rates: dict[str, list[float]] = {name: [] for name in runs}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        if args.images:
            inputs = [Path(args.images)]
            count = len(collect_images(inputs))
        else:
            inputs = [root / "in"]
            count = len(_scenes(root / "in", args.n, args.size))
        for name, kw in runs.items():  # warm-up: allocations, kernel choice, first fork
            remove_objects(net, inputs, root / f"warm-{name}", size, progress=False, **kw)  # type: ignore[arg-type]
        for rep in range(args.repeats):  # interleaved: load on the machine hits all alike
            for name, kw in runs.items():
                out = root / f"{name}-{rep}"
                t0 = time.perf_counter()
                remove_objects(net, inputs, out, size, progress=False, **kw)  # type: ignore[arg-type]
                rates[name].append(count / (time.perf_counter() - t0))
                if rep < args.repeats - 1:
                    shutil.rmtree(out)
        last = args.repeats - 1
        one, fp32, bf16 = (
            root / f"{n}-{last}" for n in ("one_at_a_time", "batched_fp32", "batched_bf16")
        )
        names = sorted(f.name for f in one.iterdir())
        identical = sum((one / f).read_bytes() == (fp32 / f).read_bytes() for f in names)
        psnrs = [_psnr(fp32 / f, bf16 / f) for f in names] if with_bf16 else []
        prepared = PreparedImages(collect_images(inputs), size)
        decoded = [prepared[i][1] for i in range(len(prepared))]
        net_b1, net_batched = _network_rates(
            net, [x for x in decoded if x is not None], batch, args.repeats
        )
    out: dict[str, object] = {}
    for name, vals in rates.items():
        out[f"images_per_s_{name}"] = round(statistics.median(vals), 2)
    out.setdefault("images_per_s_batched_bf16", None)
    default = "batched_bf16" if DEFAULT_PRECISION == "bf16" else "batched_fp32"
    out["images_per_s_batched_default"] = out[f"images_per_s_{default}"]
    base = float(out["images_per_s_one_at_a_time"])  # type: ignore[arg-type]
    for name in ("b1_workers", "batched_fp32", "batched_bf16", "batched_default"):
        rate = out[f"images_per_s_{name}"]
        out[f"{name}_over_one_at_a_time"] = None if rate is None else round(float(rate) / base, 3)  # type: ignore[arg-type]
    out["network_images_per_s_fp32_b1"] = round(net_b1, 2)
    out["network_images_per_s_fp32_batched"] = round(net_batched, 2)
    out["bound_fp32_over_one_at_a_time"] = round(net_b1 / base, 3)
    out["bound_fp32_batched_over_one_at_a_time"] = round(net_batched / base, 3)
    out.update(
        identical_files_fp32=f"{identical}/{len(names)}",
        psnr_bf16_vs_fp32_db_min=round(min(psnrs), 2) if psnrs else None,
        psnr_bf16_vs_fp32_db_median=round(statistics.median(psnrs), 2) if psnrs else None,
        bf16="measured" if with_bf16 else "skipped: this CPU emulates bf16",
        images=count,
        image_size=None if args.images else args.size,
        work_size=size or "native",
        defaults=dict(batch_size=batch, workers=workers, precision=DEFAULT_PRECISION),
        net=net.config,
        weights=args.ckpt or "random",
        repeats=args.repeats,
        allocator="retain" if retained else "system",
        threads=torch.get_num_threads(),
        torch=torch.__version__,
        machine=f"{platform.machine()} {os.cpu_count()} CPUs",
        loadavg=[round(v, 2) for v in os.getloadavg()],
        date=time.strftime("%Y-%m-%d"),
    )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
