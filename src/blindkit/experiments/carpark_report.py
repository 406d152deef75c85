"""Tables, JSON and trajectory plots of ``blindkit experiment carpark``.

The paper's figures (Tables I-III of the paper, median errors in metres) are printed beside
ours for comparison; they are quoted from the paper, not measured here.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from blindkit.downstream.plot import plot_trajectories
from blindkit.experiments.carpark_stats import ahead

__all__ = ["PAPER", "ahead_rows", "target_check", "write_report"]

ROW_NAMES = {
    "posenet": "PoseNet",
    "nonblind": "Non-blind VQ-VAE + head",
    "blind": "Car-blind VQ-VAE + head",
    "reference": "Reference: non-blind VQ-VAE + head, cars inpainted (Telea, true masks)",
}
#: The rows that compete for bold and the target; the reference is a bar, not a contender.
CONTENDERS = ("posenet", "nonblind", "blind")

#: Median errors (m) reported in the paper (Tables I, II and III), for comparison only.
PAPER: dict[str, dict[str, dict[str, float]]] = {
    "table1": {
        "posenet": {"training": 0.59, "D1T1": 8.07, "D1T2": 8.61, "D2T1": 12.99},
        "nonblind": {"training": 1.15, "D1T1": 8.68, "D1T2": 8.66, "D2T1": 13.74},
        "blind": {"training": 1.08, "D1T1": 6.87, "D1T2": 7.42, "D2T1": 12.46},
    },
    "table2": {
        "posenet": {"left": 1.64, "right": 1.74, "centre": 1.74},
        "blind": {"left": 0.99, "right": 1.08, "centre": 1.09},
    },
    "table3": {
        "posenet": {"left": 2.16, "right": 2.34, "centre": 2.24},
        "blind": {"left": 1.61, "right": 1.74, "centre": 1.62},
    },
}
COLUMNS = {
    "table1": ["training", "D1T1", "D1T2", "D1T3", "D2T1"],
    "table2": ["left", "right", "centre"],
    "table_d1t3": ["left", "right", "centre"],
    "table3": ["left", "right", "centre"],
}
UNSEEN = {
    "table1": ["D1T1", "D1T2", "D1T3", "D2T1"],
    "table2": COLUMNS["table2"],
    "table_d1t3": COLUMNS["table_d1t3"],
    "table3": COLUMNS["table3"],
}
TITLES = {
    "table1": "Table I: cross-floor (train floor 2 of D1T1, centre camera); 2-D median error (m) on floor 1",
    "table2": "Table II: cross-run (train all floors of D1T2 per camera); 6-DoF median error (m) on D1T1",
    "table_d1t3": "Table II-b (not in the paper): the same models; 6-DoF median error (m) on D1T3 "
    "(D1T1's views, day 1's light, every car redrawn)",
    "table3": "Table III: the same models; 6-DoF median error (m) on D2T1",
}
AHEAD_RULE = (
    "Bold: the row ahead in its column, the lowest mean whose gap to the next row exceeds the "
    "sum of the two rows' standard deviations over the seeds; with one seed there is no "
    "spread and no row is bold. The reference row (every car inpainted from its true mask, "
    "in training and test) is the bar of car removal and is never bold."
)


def columns(results: dict[str, Any], table: str) -> list[str]:
    """The columns of ``table`` that ``results`` has (cross-run tables: its cameras)."""
    rows = results.get(table) or {}
    have = {c for r in rows.values() for c in r}
    return [c for c in COLUMNS[table] if c in have]


def tables(results: dict[str, Any]) -> list[str]:
    """The tables of :data:`COLUMNS` that ``results`` has (no Table I without cross-floor)."""
    return [t for t in COLUMNS if results.get(t)]


def _cell(
    results: dict[str, Any], spread: dict[str, Any] | None, path: Sequence[str]
) -> tuple[float, float | None]:
    v: Any = results
    sd: Any = spread
    for k in path:
        v = v[k]
        sd = None if sd is None else sd[k]
    return float(v), (None if sd is None else float(sd))


def ahead_rows(
    results: dict[str, Any], spread: dict[str, Any] | None
) -> dict[str, dict[str, str | None]]:
    """Per table and column, the row ahead (:func:`~blindkit.experiments.carpark_stats.ahead`)."""
    out: dict[str, dict[str, str | None]] = {}
    for table in tables(results):
        rows = [m for m in CONTENDERS if m in results[table]]
        for col in columns(results, table):
            cells = {m: _cell(results, spread, (table, m, col)) for m in rows}
            out.setdefault(table, {})[col] = ahead(
                {m: c[0] for m, c in cells.items()}, {m: c[1] for m, c in cells.items()}
            )
    sens = results.get("sensitivity", {})
    rows = [m for m in CONTENDERS if m in sens]
    for col in columns(results, "table2"):
        cells = {m: _cell(results, spread, ("sensitivity", m, col, "median_t")) for m in rows}
        out.setdefault("sensitivity", {})[col] = ahead(
            {m: c[0] for m, c in cells.items()}, {m: c[1] for m, c in cells.items()}
        )
    return out


def target_check(
    results: dict[str, Any], margin: float = 0.15, spread: dict[str, Any] | None = None
) -> dict[str, dict[str, Any]]:
    """Per table and unseen column: is car-blind lowest, by how much, and beyond the spread.

    ``beyond_spread``: the best baseline's mean exceeds car-blind's by more than the sum of
    their standard deviations over the seeds (``False`` with one seed).
    """
    out: dict[str, dict[str, Any]] = {}
    for table in tables(results):
        rows = results[table]
        for col in [c for c in UNSEEN[table] if c in columns(results, table)]:
            blind, sd_blind = _cell(results, spread, (table, "blind", col))
            bases = [m for m in ("posenet", "nonblind") if m in rows]
            best = min(bases, key=lambda m: rows[m][col])
            base, sd_base = _cell(results, spread, (table, best, col))
            reduction = 1.0 - blind / base if base > 0 else 0.0
            beyond = (
                sd_blind is not None and sd_base is not None and base - blind > sd_blind + sd_base
            )
            out.setdefault(table, {})[col] = {
                "lowest": blind < base,
                "reduction": round(reduction, 4),
                "met": blind < base and reduction >= margin,
                "beyond_spread": beyond,
            }
    return out


def _fmt(v: float, sd: float | None, bold: bool) -> str:
    text = f"**{v:.2f}**" if bold else f"{v:.2f}"
    return text if sd is None else f"{text} ± {sd:.2f}"


def _table(
    table: str, results: dict[str, Any], spread: dict[str, Any] | None, lead: dict[str, Any]
) -> list[str]:
    cols = columns(results, table)
    lines = [
        f"**{TITLES[table]}** — ours (paper)",
        "",
        "| | " + " | ".join(cols) + " |",
        "|---" * (len(cols) + 1) + "|",
    ]
    for model, label in ROW_NAMES.items():
        if model not in results[table]:
            continue
        cells = []
        for c in cols:
            ours = _fmt(*_cell(results, spread, (table, model, c)), lead[table].get(c) == model)
            paper = PAPER.get(table, {}).get(model, {}).get(c)
            cells.append(f"{ours} ({paper:.2f})" if paper is not None else f"{ours} (—)")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _sensitivity(
    results: dict[str, Any], spread: dict[str, Any] | None, lead: dict[str, Any]
) -> list[str]:
    sens = results.get("sensitivity", {})
    cols = columns(results, "table2")
    ratios = sensitivity_ratios(results)
    lines = [
        "**Car sensitivity** (not in the paper): median change of the predicted pose between "
        "D1T1 and D1T3 (the same views, only the cars differ), metres (6-DoF) / degrees; "
        "the Tables II/III models; in brackets, the translation as a ratio to the non-blind "
        "row's",
        "",
        "| | " + " | ".join(cols) + " |",
        "|---" * (len(cols) + 1) + "|",
    ]
    for model, label in ROW_NAMES.items():
        if model not in sens:
            continue
        cells = []
        for c in cols:
            t = _fmt(
                *_cell(results, spread, ("sensitivity", model, c, "median_t")),
                lead["sensitivity"].get(c) == model,
            )
            r = _fmt(*_cell(results, spread, ("sensitivity", model, c, "median_rot")), False)
            rel = ratios.get(model, {}).get(c)
            cells.append(f"{t} m / {r}°" + ("" if rel is None else f" ({rel:.2f})"))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    ratio = _sensitivity_ratio(results)
    if ratio:
        text = ", ".join(f"{c} {v:.2f}" for c, v in ratio.items())
        ref = ratios.get("reference")
        beside = (
            ""
            if not ref
            else "; the reference's: " + ", ".join(f"{c} {v:.2f}" for c, v in ref.items())
        )
        lines += [
            "",
            f"Car-blind / non-blind car sensitivity (translation, means): {text}{beside}.",
        ]
    return [*lines, ""]


def sensitivity_ratios(results: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Each model's car sensitivity (translation) over the non-blind row's, per camera (means)."""
    sens = results.get("sensitivity", {})
    if "nonblind" not in sens:
        return {}
    return {
        m: {
            c: sens[m][c]["median_t"] / max(sens["nonblind"][c]["median_t"], 1e-12)
            for c in columns(results, "table2")
            if c in sens[m]
        }
        for m in ROW_NAMES
        if m in sens
    }


def _sensitivity_ratio(results: dict[str, Any]) -> dict[str, float]:
    """Car-blind over non-blind car sensitivity (translation), per camera (means)."""
    return sensitivity_ratios(results).get("blind", {})


def fractions_line(fractions: dict[str, Any] | None, where: str = "cross-run") -> str:
    """One sentence: the measured car-pixel, changed and new-car fractions, per camera.

    ``fractions`` is :func:`~blindkit.experiments.carpark_fractions.frame_fractions`'s.
    """
    if not fractions:
        return "Car-pixel fractions: not measured."
    parts = []
    for cam, runs in fractions.get("car", {}).items():
        cars = ", ".join(
            f"{r}{' (training)' if r == 'D1T2' else ''} {100 * v:.1f} %" for r, v in runs.items()
        )
        changed = ", ".join(
            f"{pair} {100 * v:.1f} %"
            for pair, v in fractions.get("changed", {}).get(cam, {}).items()
        )
        new = ", ".join(
            f"{pair} {100 * v:.1f} %" for pair, v in fractions.get("new", {}).get(cam, {}).items()
        )
        parts.append(f"{cam}: car pixels {cars}; changed {changed}; new cars {new}")
    return (
        f"Measured on the {where} frames (shares of all pixels; changed: not the same car in "
        "both runs of the same views; new cars: cars the training run never shows): "
        + "; ".join(parts)
        + "."
    )


def _per_model(by_model: dict[str, dict[str, Any]], cell: Callable[[Any], str]) -> list[str]:
    """A bullet ``- <row name>: <key> <cell>, ...`` per model of :data:`ROW_NAMES` in ``by_model``."""
    return [
        f"- {label}: " + ", ".join(f"{k} {cell(v)}" for k, v in by_model[model].items())
        for model, label in ROW_NAMES.items()
        if by_model.get(model)
    ]


def _seeds_line(meta: dict[str, Any], seeds: Sequence[Any]) -> str:
    """Which seeds the cells pool: one run's training seeds, or replicates on their own data."""
    stat = "; cells are mean ± sample standard deviation." if len(seeds) > 1 else "."
    reps = meta.get("replicates")
    if not reps:
        return f"Training seeds: {', '.join(map(str, seeds))} (the data is the same for all){stat}"
    parts = [
        f"`{r['folder']}` (data seed {r['data_seed']}, training seeds "
        f"{', '.join(map(str, r['seeds']))})"
        for r in reps
    ]
    return (
        f"Pooled replicates, each on its own rendered data: {'; '.join(parts)}; "
        f"{len(seeds)} seeds in all{stat}"
    )


def write_report(
    out: Path,
    results: dict[str, Any],
    plots: dict[str, Any],
    meta: dict[str, Any],
    spread: dict[str, Any] | None = None,
    per_seed: Sequence[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Write ``results.json``, ``results.md`` and ``plots/*.png``; return the JSON document.

    Args:
        out: the experiment's folder.
        results: the figures (with several seeds: their means).
        plots: trajectories to draw (truth and predictions per model).
        meta: preset, seeds, timings, machine, date, frame counts.
        spread: standard deviations over the seeds, the shape of ``results`` (``None``: one
            seed).
        per_seed: each seed's figures.
    """
    check = target_check(results, spread=spread)
    lead = ahead_rows(results, spread)
    files = []
    for name, entry in sorted(plots.items()):
        preds = [(ROW_NAMES[m], entry["pred"][m]) for m in ROW_NAMES if m in entry["pred"]]
        path = plot_trajectories(
            out / "plots" / f"{name}.png", entry["truth"], preds, title=name.replace("_", " ")
        )
        files.append(str(path.relative_to(out)))
    doc = {
        "results": results,
        "spread": spread,
        "ahead": lead,
        "target": check,
        "sensitivity_ratio": _sensitivity_ratio(results),
        "sensitivity_ratios": sensitivity_ratios(results),
        "paper": PAPER,
        "plots": files,
        **meta,
        "per_seed": list(per_seed) if per_seed is not None else [results],
    }
    (out / "results.json").write_text(json.dumps(doc, indent=1))
    met = all(v["met"] for t in check.values() for v in t.values())
    seeds = meta.get("seeds", [meta.get("seed", 0)])
    lines = [
        f"# Car-park localisation, preset `{meta['preset']['name']}`",
        "",
        f"{meta['date']}; {meta['machine']}; total {meta['timings_s'].get('total', 0):.0f} s"
        + (" (the pooled replicates' sum)" if meta.get("replicates") else "")
        + (
            f" (reused from an earlier run: {', '.join(meta['reused'])})."
            if meta.get("reused")
            else "."
        ),
        "",
        "Simulated car park (`blindkit.sim.carpark`), not the paper's private data: absolute errors",
        "are not comparable with the paper's; the ordering of the rows is what is reproduced.",
        "PoseNet trains from scratch here (no ImageNet weights can be downloaded).",
        "",
        _seeds_line(meta, seeds),
        AHEAD_RULE,
        "",
    ]
    fractions = fractions_line(meta.get("fractions"))
    for table in tables(results):
        lines += _table(table, results, spread, lead)
        if table == "table1":
            lines += [fractions_line(meta.get("fractions_crossfloor"), "cross-floor"), ""]
        else:
            lines += [fractions, ""]
    lines += _sensitivity(results, spread, lead)
    lines += [fractions, ""]
    lines += ["Median rotation error (degrees) of the cross-run models:", ""]
    lines += _per_model(results["rotation"], lambda v: f"{v:.1f}")
    lines += [
        "",
        "Cross-run detail: 2-D median error (m) / share of frames on the right storey:",
        "",
    ]
    lines += _per_model(
        results.get("crossrun_detail", {}),
        lambda v: f"{v['median_t2d']:.2f} m / {100 * v['floor_rate']:.0f} %",
    )
    lines += [
        "",
        "Target (car-blind lowest on every unseen column, >= 15 % below both baselines;"
        " 'beyond spread': by more than the two rows' standard deviations):",
        "",
    ]
    for table, cols in check.items():
        cells = ", ".join(
            f"{c}: {'met' if v['met'] else ('lowest' if v['lowest'] else 'not lowest')} ({100 * v['reduction']:+.0f} %"
            + (", beyond spread)" if v["beyond_spread"] else ")")
            for c, v in cols.items()
        )
        lines.append(f"- {table}: {cells}")
    lines += ["", f"**Overall: target {'met' if met else 'not met'}.**", ""]
    lines += (
        [f"Plots: {', '.join(files)}", ""]
        if files
        else ["Plots: in each replicate's own folder.", ""]
    )
    (out / "results.md").write_text("\n".join(lines))
    return doc
