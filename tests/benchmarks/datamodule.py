"""Data pipeline at full-COCO scale: setup time and memory, and data waiting in a bf16 step.

Generates (once, cached in ``--root``) a COCO-sized instance file with ``coco_gen.py``:
118,287 images, ~856k instances with COCO's per-image and per-polygon statistics, image files
a pool of real COCO128 JPEGs reused through symlinks. Then, in a fresh process (so that its
peak resident memory is the pipeline's own):

* ``BlindDataModule.setup`` with the ``data/coco_person`` recipe's settings: seconds, peak
  resident memory right after it (``ru_maxrss``), and how many images it decoded (counted);
* the first use of the training cut-out bank (``max_cutouts`` 4096 objects, decoded then);
* a training loop at 128 px, batch 16, one DataLoader worker, ``BlindTask`` on the default
  ``VQVAE2`` under bf16 autocast: per step the time blocked in ``next(loader)`` (waiting for
  data), in ``on_after_batch_transfer`` (augmentation and overlay, in the main process) and in
  the step itself. ``wait_fraction`` is total waiting over total loop time after warm-up.

Prints one JSON line. Usage:
    python tests/benchmarks/datamodule.py [--steps 12] [--warmup 3] [--images 118287]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _child(args: argparse.Namespace) -> None:
    import torch

    from blindkit.data import BlindDataModule, CocoInstances, HeldOutSplit, Overlay
    from blindkit.data import source as source_module
    from blindkit.data.class_sets import Person
    from blindkit.models import VQVAE2
    from blindkit.tasks import BlindTask

    decoded = [0]
    real = source_module.read_image

    def counting(path: object) -> torch.Tensor:
        decoded[0] += 1
        return real(path)  # type: ignore[arg-type]

    source_module.read_image = counting  # type: ignore[assignment]
    root = Path(args.root)
    src = CocoInstances(
        str(root / "annotations.json"), str(root / "images"), min_area=400, min_visibility=0.6
    )
    dm = BlindDataModule(
        sources=[src],
        class_set=Person(),
        overlay=Overlay(k_min=1, k_max=2, scale=(0.3, 0.7), rotation=10, brightness=0.1),
        image_size=args.size,
        batch_size=args.batch,
        num_workers=args.workers,
        natural_ratio=0.25,
        held_out=HeldOutSplit(0.1),
        on_bad_sample="skip",
    )
    t0 = time.perf_counter()
    dm.setup("fit")
    setup_s = time.perf_counter() - t0
    rss_gib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    at_setup = decoded[0]
    t0 = time.perf_counter()
    bank = dm.banks["train"]
    bank_s = time.perf_counter() - t0
    torch.manual_seed(0)
    task = BlindTask(VQVAE2()).train()
    opt = torch.optim.Adam(task.parameters(), lr=3e-4)
    it = iter(dm.train_dataloader())
    waits, composes, steps = [], [], []
    for i in range(args.warmup + args.steps):
        t0 = time.perf_counter()
        batch = next(it)
        t1 = time.perf_counter()
        batch = dm.on_after_batch_transfer(batch, 0)
        t2 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16):
            terms = task.compute_losses(batch)[0]
        loss = terms.total if hasattr(terms, "total") else terms["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        t3 = time.perf_counter()
        if i >= args.warmup:
            waits.append(t1 - t0)
            composes.append(t2 - t1)
            steps.append(t3 - t2)
    total = sum(waits) + sum(composes) + sum(steps)
    print(
        json.dumps(
            {
                "setup_s": round(setup_s, 1),
                "peak_rss_gib_after_setup": round(rss_gib, 2),
                "images_decoded_at_setup": at_setup,
                "bank_first_use_s": round(bank_s, 1),
                "bank_size": len(bank),
                "wait_fraction": round(sum(waits) / total, 4),
                "compose_fraction": round(sum(composes) / total, 4),
                "wait_ms_median": round(1e3 * statistics.median(waits), 1),
                "compose_ms_median": round(1e3 * statistics.median(composes), 1),
                "step_ms_median": round(1e3 * statistics.median(steps), 1),
                "train_backgrounds": len(dm.train_split.backgrounds),
                "train_naturals": len(dm.train_split.naturals),
                "train_cutout_candidates": len(dm.train_split.objects),
                "coco_rle_store_mb": round(src._store.nbytes / 1e6, 1),
                "torch_threads": torch.get_num_threads(),
                "torch": torch.__version__,
            }
        )
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", default="/tmp/blindkit_bench_coco", help="generated data (cached)")
    p.add_argument("--images", type=int, default=118_287)
    p.add_argument("--steps", type=int, default=12)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        _child(args)
        return
    from coco_gen import generate

    root = Path(args.root)
    ann = generate(root, args.images)
    n_inst = int((root / f".done-{args.images}-0").read_text())
    load_before = [round(v, 2) for v in os.getloadavg()]
    cmd = [sys.executable, __file__, "--child", *sys.argv[1:]]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    result = json.loads(out.strip().splitlines()[-1])
    result = {
        **result,
        "images": args.images,
        "instances": n_inst,
        "annotation_mib": round(ann.stat().st_size / 2**20),
        "size": args.size,
        "batch": args.batch,
        "workers": args.workers,
        "precision": "bf16-autocast",
        "steps": args.steps,
        "machine": f"{platform.machine()} x{os.cpu_count()}, {platform.system()}",
        "loadavg_before": load_before,
        "loadavg_after": [round(v, 2) for v in os.getloadavg()],
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
