"""Tables, JSON and trajectory plots of ``blindkit experiment carpark``.

The paper's figures (Tables I-III of the paper, median errors in metres) are printed beside
ours for comparison; they are quoted from the paper, not measured here.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from blindkit.downstream.plot import plot_trajectories

__all__ = ["PAPER", "target_check", "write_report"]

ROW_NAMES = {
    "posenet": "PoseNet",
    "nonblind": "Non-blind VQ-VAE + head",
    "blind": "Car-blind VQ-VAE + head",
}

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
    "table1": ["training", "D1T1", "D1T2", "D2T1"],
    "table2": ["left", "right", "centre"],
    "table3": ["left", "right", "centre"],
}
UNSEEN = {
    "table1": ["D1T1", "D1T2", "D2T1"],
    "table2": COLUMNS["table2"],
    "table3": COLUMNS["table3"],
}
TITLES = {
    "table1": "Table I: cross-floor (train floor 2 of D1T1, centre camera); 2-D median error (m) on floor 1",
    "table2": "Table II: cross-run (train all floors of D1T2 per camera); 6-DoF median error (m) on D1T1",
    "table3": "Table III: the same models; 6-DoF median error (m) on D2T1",
}


def target_check(results: dict[str, Any], margin: float = 0.15) -> dict[str, dict[str, Any]]:
    """Per table and unseen column: is car-blind lowest, and by how much below the best baseline."""
    out: dict[str, dict[str, Any]] = {}
    for table, cols in UNSEEN.items():
        rows = results[table]
        for col in cols:
            blind = rows["blind"][col]
            base = min(rows[m][col] for m in ("posenet", "nonblind") if m in rows)
            reduction = 1.0 - blind / base if base > 0 else 0.0
            out.setdefault(table, {})[col] = {
                "lowest": blind < base,
                "reduction": round(reduction, 4),
                "met": blind < base and reduction >= margin,
            }
    return out


def _table(table: str, results: dict[str, Any]) -> list[str]:
    cols = COLUMNS[table]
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
            ours = results[table][model][c]
            paper = PAPER[table].get(model, {}).get(c)
            cells.append(f"{ours:.2f} ({paper:.2f})" if paper is not None else f"{ours:.2f} (—)")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _per_model(by_model: dict[str, dict[str, Any]], cell: Callable[[Any], str]) -> list[str]:
    """A bullet ``- <row name>: <key> <cell>, ...`` per model of :data:`ROW_NAMES` in ``by_model``."""
    return [
        f"- {label}: " + ", ".join(f"{k} {cell(v)}" for k, v in by_model[model].items())
        for model, label in ROW_NAMES.items()
        if by_model.get(model)
    ]


def write_report(
    out: Path, results: dict[str, Any], plots: dict[str, Any], meta: dict[str, Any]
) -> dict[str, Any]:
    """Write ``results.json``, ``results.md`` and ``plots/*.png``; return the JSON document."""
    check = target_check(results)
    files = []
    for name, entry in sorted(plots.items()):
        preds = [
            (ROW_NAMES[m], entry["pred"][m])
            for m in ("posenet", "nonblind", "blind")
            if m in entry["pred"]
        ]
        path = plot_trajectories(
            out / "plots" / f"{name}.png", entry["truth"], preds, title=name.replace("_", " ")
        )
        files.append(str(path.relative_to(out)))
    doc = {"results": results, "target": check, "paper": PAPER, "plots": files, **meta}
    (out / "results.json").write_text(json.dumps(doc, indent=1))
    met = all(v["met"] for t in check.values() for v in t.values())
    lines = [
        f"# Car-park localisation, preset `{meta['preset']['name']}`",
        "",
        f"{meta['date']}; {meta['machine']}; total {meta['timings_s'].get('total', 0):.0f} s"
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
    ]
    for table in ("table1", "table2", "table3"):
        lines += _table(table, results)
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
        "Target (car-blind lowest on every unseen column, >= 15 % below both baselines):",
        "",
    ]
    for table, cols in check.items():
        cells = ", ".join(
            f"{c}: {'met' if v['met'] else ('lowest' if v['lowest'] else 'not lowest')} ({100 * v['reduction']:+.0f} %)"
            for c, v in cols.items()
        )
        lines.append(f"- {table}: {cells}")
    lines += ["", f"**Overall: target {'met' if met else 'not met'}.**", ""]
    lines += [f"Plots: {', '.join(files)}", ""]
    (out / "results.md").write_text("\n".join(lines))
    return doc
