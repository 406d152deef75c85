r"""A learning curve of the blind objective on real photos: is it the data or the budget?

Each point trains a blind recipe and its non-blind twin (the same recipe with only the model
changed) at one data size (``max_class_images``: training images that hold the class) and one
budget (a multiple of the recipe's ``max_steps``; the ω warm-up and ramp are fractions of the
steps, so they scale with it), at one seed, through :func:`blindkit.engine.fit`. Every pair is
scored by :func:`blindkit.evaluation.evaluate` on one fixed held-out overlay set, with the
reference (the non-blind model fed Telea's mask-given inpainting), so each row has the removal
share, the outside-M gap, the shift ratios, the probes, the perplexities and the wall times.

A point already trained in ``OUT`` (same recipe, overrides and seed) is reused, so the curve
can be grown a point at a time and over sessions::

    export OMP_NUM_THREADS=1
    blindkit data overlay-set --config coco_all_person_blind --n 400 --seed 0 --out runs/lc/set
    python tools/learning_curve.py --out runs/lc --overlay-set runs/lc/set --points all:1:0
    python tools/learning_curve.py --out runs/lc --overlay-set runs/lc/set \\
        --points 100:1:0 400:1:0 all:1:1 all:2:0 all:2:1 all:4:0 all:4:1
    python tools/learning_curve.py --out runs/lc --overlay-set runs/lc/set --report-only

A point is ``IMAGES:BUDGET:SEED`` (``all`` keeps every training image). ``OUT/results.json``,
``OUT/results.md`` and the two plots ``OUT/share_vs_data.png``, ``OUT/share_vs_budget.png``
are rewritten after each point.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import statistics
import sys
import time
from pathlib import Path
from typing import Any

COLUMNS = (
    ("images", "images"),
    ("budget", "steps"),
    ("seed", "seed"),
    ("variant", "variant"),
    ("removal_share", "removal share"),
    ("psnr_inside", "in M"),
    ("nonblind_inside", "non-blind in M"),
    ("reference_inside", "reference in M"),
    ("out_minus_nonblind", "outside M − non-blind"),
    ("shift_ratio", "shift ratio"),
    ("nonblind_shift_ratio", "non-blind shift"),
    ("reference_shift_ratio", "reference shift"),
    ("perplexity_top", "top ppl"),
    ("perplexity_bottom", "bottom ppl"),
    ("ppl_ratio_top", "top ppl ÷ non-blind"),
    ("ppl_ratio_bottom", "bottom ppl ÷ non-blind"),
    ("probe", "linear probe"),
    ("spatial_probe", "spatial probe"),
    ("wall_s", "blind wall (s)"),
    ("nonblind_wall_s", "non-blind wall (s)"),
)


def parse_point(text: str) -> tuple[int | None, float, int]:
    """``IMAGES:BUDGET:SEED`` -> (images or ``None`` for all, budget multiple, seed)."""
    try:
        images, budget, seed = text.split(":")
        return (None if images == "all" else int(images)), float(budget), int(seed)
    except ValueError:
        raise SystemExit(f"--points: {text!r} is not IMAGES:BUDGET:SEED (e.g. all:2:1)") from None


def _fit_point(
    recipe: str,
    label: str,
    images: int | None,
    steps: int,
    seed: int,
    root: Path,
    extra: dict[str, Any] | None = None,
) -> tuple[Path, float]:
    from blindkit.experiments import blindness as bn

    ds = bn._Dataset(label, recipe, [], {})
    overrides: dict[str, Any] = {
        "trainer.max_steps": steps,
        "trainer.enable_progress_bar": False,
        "data.init_args.max_class_images": images,
        **(extra or {}),
    }
    _check_record(root, recipe, overrides, seed)
    out = bn._fit(ds, label, overrides, {}, root, seed, False, bn._Log())
    assert out is not None
    return out


def _check_record(root: Path, recipe: str, overrides: dict[str, Any], seed: int) -> None:
    """Refuse to replace a finished run that another setting trained; adopt another spelling.

    The harness's ``_fit`` retrains a folder whose record differs from the request, deleting
    the finished run. Here a record that differs only in how the folder was written
    (relative or absolute) is rewritten to this call's spelling and reused; any other
    difference stops the curve with the folder and the keys that differ.
    """
    done = root / "done.json"
    if not done.is_file():
        return
    info = json.loads(done.read_text())
    stored = info.get("run", {})
    want = {**overrides, "seed_everything": seed, "trainer.default_root_dir": str(root)}
    have = dict(stored.get("overrides", {}))
    same_dir = Path(have.get("trainer.default_root_dir", "")).resolve() == root.resolve()
    if same_dir:
        have["trainer.default_root_dir"] = str(root)
    diff = sorted(k for k in set(have) | set(want) if have.get(k) != want.get(k))
    if stored.get("recipes") != [recipe] or diff:
        raise SystemExit(
            f"{root}: a finished run with other settings is there ({diff or 'recipes'}); "
            "move it away or choose another --out"
        )
    if stored["overrides"] != have:  # only the folder's spelling: adopt this call's
        info["run"]["overrides"] = have
        done.write_text(json.dumps(info))


def run_point(
    args: argparse.Namespace, point: tuple[int | None, float, int]
) -> dict[str, Any] | None:
    """Train (or reuse) one point's blind model and twin, and score them.

    With ``--train-only blind`` (or ``twin``) only that model is trained and ``None`` is
    returned: two processes can train a point's two models side by side, and a later call
    without the flag reuses both and scores them.
    """
    from blindkit.evaluation import evaluate
    from blindkit.experiments.blindness import _row
    from blindkit.recipe import load_recipe

    images, budget, seed = point
    steps = round(load_recipe(args.recipe)["trainer"]["max_steps"] * budget)
    tag = f"{'all' if images is None else images}_x{budget:g}_s{seed}"
    extra = dict(_parse_set(t) for t in args.blind_set)
    variant = "".join(
        "_" + re.sub(r"[^A-Za-z0-9.]+", "-", f"{k.rsplit('.', 1)[-1]}{v}").strip("-")
        for k, v in sorted(extra.items())
    )
    blind = (
        None
        if args.train_only == "twin"
        else _fit_point(
            args.recipe,
            "blind",
            images,
            steps,
            seed,
            args.out / "train" / f"blind_{tag}{variant}",
            extra,
        )
    )
    if args.train_only == "blind":
        return None
    twin = _fit_point(
        args.twin, "nonblind", images, steps, seed, args.out / "train" / f"nonblind_{tag}"
    )
    if args.train_only == "twin" or blind is None:
        return None
    metrics = evaluate(
        blind[0],
        args.overlay_set,
        baseline_ckpt=twin[0],
        out_dir=args.out / "eval" / f"{tag}{variant}",
        batch_size=50,
        progress=False,
    )
    row = _row(metrics, blind[0], blind[1])
    row.update(images=images or "all", budget=steps, seed=seed, nonblind_wall_s=round(twin[1], 1))
    if row.get("psnr_outside") is not None and row.get("nonblind_outside") is not None:
        row["out_minus_nonblind"] = row["psnr_outside"] - row["nonblind_outside"]
    for lv in ("top", "bottom"):
        nb = row.get(f"nonblind_perplexity_{lv}")
        row[f"ppl_ratio_{lv}"] = row[f"perplexity_{lv}"] / nb if nb else None
    row["tag"] = tag + variant
    row["variant"] = variant.lstrip("_") or "shipped"
    return row


def _parse_set(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` (a dotted override of the blind model only; VALUE read as YAML)."""
    import yaml

    key, sep, value = text.partition("=")
    if not sep or not key:
        raise SystemExit(f"--blind-set: {text!r} is not KEY=VALUE")
    return key, yaml.safe_load(value)


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"
    return str(v)


def write_table(rows: list[dict[str, Any]], path: Path) -> None:
    """``results.md``: one line per point, in the order of data size, budget and seed."""
    head = "| " + " | ".join(name for _, name in COLUMNS) + " |"
    rule = "|" + "---|" * len(COLUMNS)
    lines = [head, rule]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(k)) for k, _ in COLUMNS) + " |")
    path.write_text("\n".join(lines) + "\n")


def _groups(
    rows: list[dict[str, Any]], key: str, fixed: dict[str, Any]
) -> list[tuple[float, list[float]]]:
    by: dict[float, list[float]] = {}
    for r in rows:
        if all(r.get(k) == v for k, v in fixed.items()) and r.get("removal_share") is not None:
            x = r[key]
            by.setdefault(float(x), []).append(float(r["removal_share"]))
    return sorted(by.items())


def plot(points: list[tuple[float, list[float]]], xlabel: str, title: str, path: Path) -> None:
    """A line of the mean removal share against a log x axis, each seed a dot."""
    import cv2
    import numpy as np

    w, h, m = 520, 360, 60
    img = np.full((h, w, 3), 255, np.uint8)
    if not points:
        cv2.imwrite(str(path), img)
        return
    xs = [math.log(x) for x, _ in points]
    x0, x1 = min(xs), max(xs)
    x0, x1 = (x0 - 0.5, x1 + 0.5) if x0 == x1 else (x0 - 0.1 * (x1 - x0), x1 + 0.1 * (x1 - x0))
    y0, y1 = 0.0, max(0.6, max(max(v) for _, v in points) * 1.1)

    def px(x: float, y: float) -> tuple[int, int]:
        return (
            int(m + (math.log(x) - x0) / (x1 - x0) * (w - 2 * m)),
            int(h - m - (y - y0) / (y1 - y0) * (h - 2 * m)),
        )

    cv2.rectangle(img, (m, m), (w - m, h - m), (0, 0, 0), 1)
    for yt in np.arange(0.0, y1 + 1e-9, 0.1):
        p = px(math.exp(x0), float(yt))
        cv2.line(img, (m, p[1]), (w - m, p[1]), (225, 225, 225), 1)
        cv2.putText(img, f"{yt:.1f}", (8, p[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    target = px(math.exp(x0), 0.5)[1]
    cv2.line(img, (m, target), (w - m, target), (0, 0, 200), 1, cv2.LINE_AA)
    cv2.putText(
        img, "target 0.5", (w - m - 80, target - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 200), 1
    )
    means = [(x, statistics.fmean(v)) for x, v in points]
    cv2.polylines(
        img, [np.array([px(x, y) for x, y in means], np.int32)], False, (200, 80, 0), 2, cv2.LINE_AA
    )
    for x, v in points:
        for y in v:
            cv2.circle(img, px(x, y), 4, (200, 80, 0), -1, cv2.LINE_AA)
        p = px(x, y0)
        cv2.putText(
            img, f"{x:g}", (p[0] - 12, h - m + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1
        )
    cv2.putText(img, title, (m, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, xlabel, (w // 2 - 60, h - 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    cv2.putText(img, "removal share", (4, m - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    cv2.imwrite(str(path), img)


def report(out: Path, rows: list[dict[str, Any]], base_steps: int, n_all: int | None) -> None:
    """Rewrite the results, the table and the two plots from ``rows``."""

    def key(r: dict[str, Any]) -> tuple[float, int, int]:
        images = float("inf") if r["images"] == "all" else float(r["images"])
        return images, int(r["budget"]), int(r["seed"])

    rows = sorted(rows, key=key)
    (out / "results.json").write_text(json.dumps({"rows": rows}, indent=1))
    write_table(rows, out / "results.md")
    rows = [r for r in rows if r.get("variant", "shipped") == "shipped"]  # the plots' curve
    data_rows = [
        {**r, "n": float(n_all if r["images"] == "all" and n_all else r["images"])}
        for r in rows
        if r["budget"] == base_steps and (r["images"] != "all" or n_all)
    ]
    plot(
        _groups(data_rows, "n", {}),
        "training person images",
        f"removal share vs data ({base_steps} steps)",
        out / "share_vs_data.png",
    )
    plot(
        _groups(rows, "budget", {"images": "all"}),
        "optimiser steps",
        "removal share vs budget (all images)",
        out / "share_vs_budget.png",
    )


def main(argv: list[str] | None = None) -> int:
    """Train and score the points asked for, then rewrite the results."""
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--overlay-set", type=Path, required=True, help="a held-out overlay set")
    ap.add_argument("--recipe", default="experiments/coco_all_person_blind")
    ap.add_argument("--twin", default="experiments/coco_all_person_nonblind")
    ap.add_argument("--points", nargs="*", default=[], help="IMAGES:BUDGET:SEED ...")
    ap.add_argument(
        "--blind-set",
        nargs="*",
        default=[],
        help="KEY=VALUE overrides of the blind model only (the twin is reused): a variant",
    )
    ap.add_argument(
        "--n-all", type=int, default=None, help="training class images of 'all' (for the plot)"
    )
    ap.add_argument(
        "--train-only",
        choices=("blind", "twin"),
        default=None,
        help="train only this model of each point, score nothing",
    )
    ap.add_argument("--report-only", action="store_true", help="rewrite the table and plots")
    args = ap.parse_args(argv)
    import torch

    from blindkit.recipe import load_recipe

    torch.set_num_threads(1)
    args.out = args.out.resolve()  # one spelling of every run's folder in its record
    args.out.mkdir(parents=True, exist_ok=True)
    store = args.out / "results.json"
    rows: list[dict[str, Any]] = json.loads(store.read_text())["rows"] if store.is_file() else []
    base_steps = int(load_recipe(args.recipe)["trainer"]["max_steps"])
    if not args.report_only:
        for text in args.points:
            t0 = time.perf_counter()
            row = run_point(args, parse_point(text))
            if row is None:  # --train-only
                continue
            if store.is_file():  # another process of the curve may have added points
                rows = json.loads(store.read_text())["rows"]
            rows = [r for r in rows if r.get("tag") != row["tag"]] + [row]
            report(args.out, rows, base_steps, args.n_all)
            print(
                f"[curve] {row['tag']}: share {_fmt(row.get('removal_share'))}, outside "
                f"{_fmt(row.get('out_minus_nonblind'))} dB, shift {_fmt(row.get('shift_ratio'))} "
                f"(reference {_fmt(row.get('reference_shift_ratio'))}), ppl ratio "
                f"{_fmt(row.get('ppl_ratio_top'))}/{_fmt(row.get('ppl_ratio_bottom'))}, "
                f"{time.perf_counter() - t0:.0f} s",
                flush=True,
            )
    report(args.out, rows, base_steps, args.n_all)
    return 0


if __name__ == "__main__":
    sys.exit(main())
