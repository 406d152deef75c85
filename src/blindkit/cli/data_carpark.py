"""``blindkit data carpark``: the options of the car-park simulator's writer.

What is written, and how, is :mod:`blindkit.sim.carpark.writer`.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import torch

from blindkit.cli.messages import report_write
from blindkit.cli.options import (
    OneLineParser,
    device,
    float_above,
    float_in_range,
    int_in_range,
    not_writable,
    seed_type,
)
from blindkit.files import shown, shown_text
from blindkit.outputs import clean_stale
from blindkit.sim.carpark import writer
from blindkit.sim.carpark.camera import find_camera
from blindkit.sim.carpark.distraction import LEVELS, level
from blindkit.sim.carpark.scene import RunSpec, SimError
from blindkit.sim.carpark.writer import CarparkData, write_pretrain, write_preview, write_run

__all__ = ["main"]


def _ints(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="blindkit data carpark", description=(writer.__doc__ or "").split("\n")[0]
    )
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument(
        "--size", type=int_in_range(8, 4096), default=128, help="image side in pixels (128)"
    )
    p.add_argument("--floors", type=int_in_range(1, 100), default=6, help="storeys (default 6)")
    p.add_argument("--runs", default="D1T1,D1T2,D2T1", help="runs, e.g. D1T1,D1T3c1r1")
    p.add_argument("--cameras", default="left,right,centre", help="rig cameras to render")
    p.add_argument("--spacing", type=float_above(0), default=0.5, help="metres between frames")
    p.add_argument("--only-floors", type=_ints, default=None, help="keep frames on these floors")
    p.add_argument("--seed", type=seed_type, default=0, help="base seed")
    p.add_argument(
        "--occupancy", type=float_in_range(0, 1), default=0.75, help="mean bay occupancy"
    )
    p.add_argument(
        "--churn", type=float_in_range(0, 1), default=0.1, help="fraction of cars changed per run"
    )
    p.add_argument(
        "--distraction",
        choices=sorted(LEVELS),
        default=None,
        help="a named distraction level (sets occupancy, churn, wall bays, camera height; "
        "the flags below override it)",
    )
    p.add_argument("--wall-bays", action="store_true", default=None, help="bays along the walls")
    p.add_argument(
        "--car-scale", type=float_in_range(0.25, 2), default=None, help="car size multiplier (1)"
    )
    p.add_argument(
        "--camera-height",
        type=float_in_range(0.1, 2.5),
        default=None,
        help="camera height above the floor in metres (the rig's own)",
    )
    p.add_argument(
        "--steady-occupancy",
        action="store_true",
        default=None,
        help="keep each run's occupancy at the day's (the default arrival rate lets it grow)",
    )
    p.add_argument("--floor-cues", action="store_true", help="colour-code the floors")
    p.add_argument("--fog", type=float_in_range(0), default=0.0, help="fog density per metre")
    p.add_argument(
        "--pretrain",
        type=int_in_range(0),
        default=0,
        metavar="N",
        help="also write N pretraining pairs",
    )
    p.add_argument(
        "--pretrain-days", type=int_in_range(1), default=4, help="days of the pretraining split"
    )
    p.add_argument("--preview", action="store_true", help="write a preview picture")
    p.add_argument("--preview-out", type=Path, default=None, help="preview path (DIR/preview.png)")
    p.add_argument("--batch", type=int_in_range(1), default=8, help="views per render call")
    p.add_argument("--threads", type=int_in_range(1), default=None, help="torch CPU threads")
    p.add_argument("--device", type=device, default="cpu", help="render device (cpu, cuda)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument(
        "--overwrite", action="store_true", help="replace runs already in --out (refused otherwise)"
    )
    return p


def _check_out(args: argparse.Namespace, runs: Sequence[str]) -> list[Path]:
    """Refuse, before any rendering, outputs that exist (unless ``--overwrite``).

    Returns:
        The files and folders the command will write.
    """
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise SimError(f"--out {shown(out)} is a file, not a folder")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise SimError(f"--out {shown(out)} is under the file {shown(parent)}")
            if not os.access(parent, os.W_OK | os.X_OK):
                why = not_writable(parent)
                raise SimError(
                    f"--out {shown(out)}: the folder {shown(parent)} is not writable: {why}"
                )
            break
    if out.is_dir() and not os.access(out, os.W_OK | os.X_OK):
        raise SimError(f"--out {shown(out)}: the folder is not writable: {not_writable(out)}")
    targets = [out / RunSpec.parse(r).name for r in runs] + [out / "pretrain"] * bool(args.pretrain)
    if args.preview:
        targets.append(args.preview_out or out / "preview.png")
    existing = [t for t in targets if t.exists() or t.is_symlink()]
    if existing and not args.overwrite:
        raise SimError(
            f"{shown(existing[0])} already exists; choose a new --out or pass --overwrite to "
            "replace it"
        )
    return targets


def _with_distraction(
    data: CarparkData, args: argparse.Namespace, argv: Sequence[str]
) -> CarparkData:
    """``data`` with ``--distraction``'s level, then the flags the user gave on top of it."""
    if args.distraction is not None:
        data = level(args.distraction).apply(data)
        given = {a.split("=", 1)[0] for a in argv}
        if "--occupancy" in given:
            data = replace(data, occupancy=args.occupancy)
        if "--churn" in given:
            data = replace(data, churn=args.churn)
    extra = {
        "wall_bays": args.wall_bays,
        "car_scale": args.car_scale,
        "camera_height": args.camera_height,
        "steady_occupancy": args.steady_occupancy,
    }
    return replace(data, **{k: v for k, v in extra.items() if v is not None})


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit data carpark``."""
    args = _parser().parse_args(list(argv))
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        runs = [r.strip() for r in args.runs.split(",") if r.strip()]
        for r in runs:
            RunSpec.parse(r)
        targets = _check_out(args, runs)
        clean_stale("blindkit data carpark", *targets)  # what a killed run left beside them
        data = CarparkData(
            size=args.size,
            floors=args.floors,
            seed=args.seed,
            occupancy=args.occupancy,
            churn=args.churn,
            floor_cues=args.floor_cues,
            fog=args.fog,
            spacing=args.spacing,
            batch=args.batch,
            device=args.device,
        )
        data = _with_distraction(data, args, argv)
        cameras = [c.strip() for c in args.cameras.split(",") if c.strip()]
        for c in cameras:
            find_camera(c)
        for r in runs:
            write_run(args.out, data, r, cameras, args.only_floors, progress=not args.quiet)
        if args.pretrain:
            write_pretrain(
                args.out, data, args.pretrain, args.pretrain_days, progress=not args.quiet
            )
        if args.preview:
            path = args.preview_out or args.out / "preview.png"
            write_preview(
                path, replace(data), runs or ["D1T1"], cameras[-1] if cameras else "centre"
            )
            print(f"preview: {shown(path)}")
    except (SimError, ValueError) as exc:
        print(f"blindkit data carpark: error: {shown_text(str(exc))}", file=sys.stderr)
        return 2
    except OSError as exc:  # FileError names the file; a bare one is named here
        return report_write("blindkit data carpark", exc, args.out)
    print(f"wrote {shown(args.out)}")
    return 0
