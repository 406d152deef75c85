"""``blindkit experiment blindness``: the options of the blindness experiment.

The experiment itself is :mod:`blindkit.experiments.blindness`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from blindkit.experiments.blindness import (
    DATASETS,
    PRESETS,
    VARIANTS,
    BlindnessError,
    run_blindness,
)
from blindkit.files import shown_text

__all__ = ["main"]


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit experiment blindness``."""
    ap = argparse.ArgumentParser(
        prog="blindkit experiment blindness",
        description="Train the non-blind baseline and blind variants at an equal budget on the "
        "car park and COCO128, score them on held-out data, write OUT/results.md and .json.",
    )
    ap.add_argument("--out", type=Path, default=Path("runs/blindness"), help="output folder")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="small", help="run size")
    ap.add_argument(
        "--variants",
        default="paper,code,code_image,warmup_w1,warmup_w03",
        help=f"comma-separated, from: {', '.join(VARIANTS)}",
    )
    ap.add_argument(
        "--datasets",
        default=",".join(DATASETS),
        help=f"comma-separated, from: {', '.join(DATASETS)}",
    )
    ap.add_argument("--seeds", type=int, default=1, help="trainings per variant (seeds 0..N-1)")
    ap.add_argument(
        "--coco-root", type=Path, default=Path("../shared/data/coco128"), help="COCO128 folder"
    )
    ap.add_argument("--force", action="store_true", help="train again where a run exists")
    ap.add_argument(
        "--no-train",
        action="store_true",
        help="score only the trainings already finished in --out (skip the others)",
    )
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (0: default)")
    args = ap.parse_args(list(argv))
    try:
        run_blindness(
            args.out,
            PRESETS[args.preset],
            [v for v in args.variants.split(",") if v],
            [d for d in args.datasets.split(",") if d],
            args.seeds,
            args.coco_root,
            args.force,
            args.threads or None,
            not args.no_train,
        )
    except (ValueError, OSError, BlindnessError) as exc:
        print(f"blindkit experiment blindness: error: {shown_text(str(exc))}", file=sys.stderr)
        return 2
    print(f"results: {args.out / 'results.md'}")
    return 0
