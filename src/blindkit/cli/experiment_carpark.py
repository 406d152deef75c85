"""``blindkit experiment carpark``: the options of the car-park experiment.

The experiment itself is :func:`blindkit.experiments.carpark.run_experiment`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from blindkit.cli.options import seed_type
from blindkit.experiments import carpark
from blindkit.experiments.carpark import PRESETS, run_experiment
from blindkit.experiments.carpark_merge import merge_runs
from blindkit.experiments.carpark_sweep import parse_levels, run_sweep
from blindkit.files import shown_text

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    """Every option of ``blindkit experiment carpark``."""
    ap = argparse.ArgumentParser(
        prog="blindkit experiment carpark", description=(carpark.__doc__ or "").split("\n")[0]
    )
    ap.add_argument("--preset", choices=sorted(PRESETS), default="small", help="protocol size")
    ap.add_argument("--out", type=Path, default=Path("runs/carpark"), help="output folder")
    ap.add_argument(
        "--seed", type=seed_type, default=0, help="seed of the data and of the first training"
    )
    ap.add_argument("--reuse", action="store_true", help="keep data and encoders already in --out")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (preset default)")
    ap.add_argument("--seeds", type=int, default=1, help="training seeds (mean +- sd per cell)")
    ap.add_argument(
        "--merge",
        metavar="DIR,DIR,...",
        help="train nothing: pool the seeds of these finished runs (each on its own data, "
        "e.g. --seed 0 and --seed 1) into one report in --out",
    )
    ap.add_argument(
        "--sweep",
        metavar="LEVEL,LEVEL,...",
        help="run the preset at each level of distraction (blindkit.sim.carpark.distraction: "
        "today, busy, full, ...) in --out/<level>, and write one table per level in "
        "--out/report.md, --out/sweep.json and the plot --out/sweep.png; levels already "
        "finished in --out are reused",
    )
    return ap


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit experiment carpark``."""
    args = _parser().parse_args(list(argv))
    try:
        if args.merge:
            doc = merge_runs(args.out, [Path(d) for d in args.merge.split(",") if d])
            print((args.out / "results.md").read_text())
            return 0
        preset = replace(PRESETS[args.preset], seeds=args.seeds)
        if args.threads is not None:
            preset = replace(preset, threads=args.threads)
        if args.sweep is not None:
            if args.reuse:
                raise ValueError("--sweep reuses finished levels by itself; leave out --reuse")
            run_sweep(args.out, preset, parse_levels(args.sweep), args.seed)
            print((args.out / "report.md").read_text())
            return 0
        doc = run_experiment(args.out, preset, args.seed, args.reuse)
    except (ValueError, OSError) as exc:
        print(f"blindkit experiment carpark: error: {shown_text(str(exc))}", file=sys.stderr)
        return 2
    print((args.out / "results.md").read_text())
    return 0 if doc else 1
