"""``blindkit experiment quickstart``: the options of the quickstart experiment.

The experiment itself is :mod:`blindkit.experiments.quickstart`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from blindkit.cli.options import seed_type
from blindkit.experiments.quickstart import PRESETS, QuickstartError, run_quickstart
from blindkit.experiments.quickstart_report import print_headline
from blindkit.files import shown_text

__all__ = ["main"]


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit experiment quickstart``."""
    ap = argparse.ArgumentParser(
        prog="blindkit experiment quickstart",
        description="Render car-park data, train a car-blind encoder and a non-blind baseline "
        "with recipes/quickstart.yaml, evaluate them against mask-given inpainting, write "
        "OUT/report.md.",
    )
    ap.add_argument("--out", type=Path, default=Path("runs/quickstart"), help="output folder")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="default", help="run size")
    ap.add_argument("--seed", type=seed_type, default=0, help="seed of the data and the trainings")
    ap.add_argument("--force-data", action="store_true", help="re-render data already in --out")
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch CPU threads (1: on a shared 2-core CPU one thread was several times faster "
        "than two; 0 keeps torch's default)",
    )
    args = ap.parse_args(list(argv))
    try:
        summary = run_quickstart(
            args.out, PRESETS[args.preset], args.seed, args.force_data, args.threads or None
        )
    except (ValueError, OSError, QuickstartError) as exc:
        print(f"blindkit experiment quickstart: error: {shown_text(str(exc))}", file=sys.stderr)
        return 2
    print_headline(summary, args.out)
    return 0
