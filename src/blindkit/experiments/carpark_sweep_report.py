"""The distraction sweep's report: one table per level, ``sweep.json`` and the plot ``sweep.png``.

Each level's table has the four rows of the experiment (PoseNet, the non-blind and car-blind
encoders + head, and the reference: the non-blind encoder + head on frames with every car
inpainted from its true mask), the 6-DoF median error on D1T1, D1T3 and D2T1 and the car
sensitivity with its ratio to the non-blind row, per camera, and states the level's measured
car-pixel, changed and new-car fractions. The plot is the 6-DoF median on the changed-car runs
(D1T3: every car redrawn; D2T1: another day) against the car-pixel fraction of that run, one
line per model, with the seeds' mean +- standard deviation as error bars. Drawn with OpenCV.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from blindkit.experiments.carpark_report import ROW_NAMES, columns, fractions_line
from blindkit.experiments.carpark_stats import mean_sd
from blindkit.images import write_uint8

__all__ = ["CHANGED_RUNS", "plot_sweep", "write_sweep"]

#: The runs whose cars changed against the training run D1T2, with their table.
CHANGED_RUNS = (("table_d1t3", "D1T3"), ("table3", "D2T1"))
_RUNS = (("table2", "D1T1"), *CHANGED_RUNS)
_SHORT = {
    "posenet": "PoseNet",
    "nonblind": "non-blind + head",
    "blind": "car-blind + head",
    "reference": "reference (cars inpainted)",
}
_COLOURS = {  # BGR
    "posenet": (40, 39, 214),
    "nonblind": (180, 119, 31),
    "blind": (44, 160, 44),
    "reference": (127, 127, 127),
}


def _seed_values(doc: Mapping[str, Any], table: str, model: str, cam: str) -> list[float]:
    return [float(s[table][model][cam]) for s in doc["per_seed"] if model in s.get(table, {})]


def _level_figures(doc: Mapping[str, Any]) -> dict[str, Any]:
    """The sweep's figures of one level: medians, car sensitivity and ratios per camera."""
    res = doc["results"]
    cams = columns(res, "table2")
    fig: dict[str, Any] = {"cameras": cams, "median_t": {}, "sensitivity": {}, "ratios": {}}
    for model in ROW_NAMES:
        if model not in res["table2"]:
            continue
        for cam in cams:
            for table, run in _RUNS:
                m, sd = mean_sd(_seed_values(doc, table, model, cam))
                cell = {"mean": m, "sd": sd, "seeds": _seed_values(doc, table, model, cam)}
                fig["median_t"].setdefault(model, {}).setdefault(cam, {})[run] = cell
            vals = [float(s["sensitivity"][model][cam]["median_t"]) for s in doc["per_seed"]]
            m, sd = mean_sd(vals)
            fig["sensitivity"].setdefault(model, {})[cam] = {"mean": m, "sd": sd}
    med, sens = fig["median_t"], fig["sensitivity"]
    for model in ("blind", "reference"):
        if model not in med:
            continue
        for cam in cams:
            r: dict[str, float] = {}
            for base in ("nonblind", "posenet"):
                for _, run in CHANGED_RUNS:
                    b = med[base][cam][run]["mean"]
                    r[f"{run} / {base}"] = med[model][cam][run]["mean"] / max(b, 1e-12)
            nb = sens["nonblind"][cam]["mean"]
            r["car sensitivity / nonblind"] = sens[model][cam]["mean"] / max(nb, 1e-12)
            fig["ratios"].setdefault(model, {})[cam] = r
    return fig


def _cell(c: Mapping[str, Any]) -> str:
    return f"{c['mean']:.2f}" + ("" if c["sd"] is None else f" ± {c['sd']:.2f}")


def _level_table(name: str, doc: Mapping[str, Any], fig: Mapping[str, Any]) -> list[str]:
    cams = fig["cameras"]
    d = doc.get("distraction") or {"name": name}
    settings = ", ".join(f"{k} {v}" for k, v in d.items() if k != "name")
    seeds = doc.get("seeds", [])
    head = [f"{run} {cam}" for cam in cams for _, run in _RUNS]
    head += [f"car sensitivity {cam} (÷ non-blind)" for cam in cams]
    lines = [
        f"### Level `{name}` ({settings})",
        "",
        f"6-DoF median error (m), training seeds {', '.join(map(str, seeds))}"
        + (" (mean ± sd)" if len(seeds) > 1 else "")
        + f"; from `{name}/results.md`, total {doc.get('timings_s', {}).get('total', 0):.0f} s.",
        "",
        "| | " + " | ".join(head) + " |",
        "|---" * (len(head) + 1) + "|",
    ]
    sens, med = fig["sensitivity"], fig["median_t"]
    for model, label in ROW_NAMES.items():
        if model not in med:
            continue
        cells = [_cell(med[model][cam][run]) for cam in cams for _, run in _RUNS]
        for cam in cams:
            ratio = sens[model][cam]["mean"] / max(sens["nonblind"][cam]["mean"], 1e-12)
            cells.append(f"{_cell(sens[model][cam])} ({ratio:.2f})")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", fractions_line(doc.get("fractions")), ""]
    for model in ("blind", "reference"):
        for cam, r in fig["ratios"].get(model, {}).items():
            text = ", ".join(f"{k} {v:.2f}" for k, v in r.items())
            lines.append(f"- {_SHORT[model]}, {cam}: {text}")
    return [*lines, ""]


def _x(doc: Mapping[str, Any], cam: str, run: str) -> float:
    return float(doc["fractions"]["car"][cam][run])


_PW, _PH, _LEFT, _RIGHT, _TOP, _BOTTOM = 460, 340, 60, 16, 56, 46


def _px(box: tuple[float, ...], x: float, y: float) -> tuple[int, int]:
    """Pixel of the data point ``(x, y)`` in the panel ``box = (left px, x0, x1, y0, y1)``."""
    ox, x0, x1, y0, y1 = box
    u = ox + _LEFT + (x - x0) / (x1 - x0) * (_PW - _LEFT - _RIGHT)
    v = _TOP + (1 - (y - y0) / (y1 - y0)) * (_PH - _TOP - _BOTTOM)
    return round(u), round(v)


def plot_sweep(
    path: Path, docs: Mapping[str, Mapping[str, Any]], figs: Mapping[str, Mapping[str, Any]]
) -> Path:
    """Draw the changed-car runs' 6-DoF median against the car-pixel fraction, per model.

    One panel per changed-car run (D1T3, D2T1) of the first camera; a line per model through
    the levels (by car-pixel fraction), error bars of +- one standard deviation over seeds.
    """
    cam = next(iter(figs.values()))["cameras"][0]
    pw, ph, left = _PW, _PH, _LEFT
    img = np.full((ph + 40, 2 * pw, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    models = [m for m in ROW_NAMES if all(m in f["median_t"] for f in figs.values())]
    for i, (_, run) in enumerate(CHANGED_RUNS):
        ox = i * pw
        pts = {
            m: sorted(
                ((_x(docs[n], cam, run), figs[n]["median_t"][m][cam][run]) for n in figs),
                key=lambda p: p[0],
            )
            for m in models
        }
        xs = [x for v in pts.values() for x, _ in v]
        ys = [c["mean"] + (c["sd"] or 0.0) for v in pts.values() for _, c in v]
        ys += [c["mean"] - (c["sd"] or 0.0) for v in pts.values() for _, c in v]
        x0, x1 = min(xs), max(xs)
        pad = max(0.02, 0.1 * (x1 - x0))
        x0, x1 = max(0.0, x0 - pad), x1 + pad
        y0, y1 = 0.0, max(max(ys) * 1.1, 1e-3)

        box = (ox, x0, x1, y0, y1)

        def px(x: float, y: float, box: tuple[float, ...] = box) -> tuple[int, int]:
            return _px(box, x, y)

        cv2.rectangle(img, px(x0, y1), px(x1, y0), (0, 0, 0), 1)
        for k in range(5):
            xv, yv = x0 + k * (x1 - x0) / 4, y0 + k * (y1 - y0) / 4
            u, v = px(xv, y0)
            cv2.line(img, (u, v), (u, v + 4), (0, 0, 0), 1)
            cv2.putText(img, f"{100 * xv:.1f}%", (u - 16, v + 18), font, 0.4, (0, 0, 0), 1)
            u, v = px(x0, yv)
            cv2.line(img, (u - 4, v), (u, v), (0, 0, 0), 1)
            cv2.putText(img, f"{yv:.1f}", (u - 40, v + 4), font, 0.4, (0, 0, 0), 1)
        title = f"{run} ({cam}): 6-DoF median (m) vs car pixels"
        cv2.putText(img, title, (ox + left, 20), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(
            img, f"car-pixel fraction of {run}", (ox + left + 90, ph - 8), font, 0.42, (0, 0, 0), 1
        )
        for n in figs:  # each level's name at its car-pixel fraction
            u, v = px(_x(docs[n], cam, run), y0)
            cv2.line(img, (u, v), (u, v - 6), (120, 120, 120), 1)
            cv2.putText(
                img,
                n,
                (u + 2, v - 8 - 12 * (list(figs).index(n) % 2)),
                font,
                0.35,
                (90, 90, 90),
                1,
                cv2.LINE_AA,
            )
        for m in models:
            colour = _COLOURS[m]
            line = [px(x, c["mean"]) for x, c in pts[m]]
            if len(line) > 1:
                cv2.polylines(img, [np.array(line, np.int32)], False, colour, 2, cv2.LINE_AA)
            for x, c in pts[m]:
                u, v = px(x, c["mean"])
                cv2.circle(img, (u, v), 4, colour, -1, cv2.LINE_AA)
                if c["sd"]:
                    lo, hi = px(x, c["mean"] - c["sd"]), px(x, c["mean"] + c["sd"])
                    cv2.line(img, lo, hi, colour, 1, cv2.LINE_AA)
                    cv2.line(img, (u - 4, lo[1]), (u + 4, lo[1]), colour, 1)
                    cv2.line(img, (u - 4, hi[1]), (u + 4, hi[1]), colour, 1)
    for j, m in enumerate(models):
        u, v = 20 + j * (2 * pw - 40) // max(len(models), 1), ph + 24
        cv2.line(img, (u, v - 4), (u + 24, v - 4), _COLOURS[m], 2, cv2.LINE_AA)
        cv2.putText(img, _SHORT[m], (u + 30, v), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    seeds = {len(d.get("seeds", [])) for d in docs.values()}
    note = f"error bars: +-1 sd over {'/'.join(map(str, sorted(seeds)))} seed(s)"
    cv2.putText(img, note, (left, 40), font, 0.4, (80, 80, 80), 1, cv2.LINE_AA)
    return write_uint8(path, img)


def write_sweep(
    out: Path, docs: Mapping[str, Mapping[str, Any]], reused: Sequence[str] = ()
) -> dict[str, Any]:
    """Write ``report.md``, ``sweep.json`` and ``sweep.png`` of a sweep; return the JSON.

    Args:
        out: the sweep's folder.
        docs: level name -> that level's ``results.json`` document, in the tables' order.
        reused: the levels reused from an earlier session.
    """
    figs = {name: _level_figures(doc) for name, doc in docs.items()}
    png = plot_sweep(out / "sweep.png", docs, figs)
    first = next(iter(docs.values()))
    preset = first["preset"]["name"]
    doc = {
        "preset": first["preset"],
        "levels": {
            name: {
                "distraction": d.get("distraction"),
                "fractions": d.get("fractions"),
                "seeds": d.get("seeds"),
                "timings_s": d.get("timings_s"),
                "machine": d.get("machine"),
                **figs[name],
            }
            for name, d in docs.items()
        },
        "reused": list(reused),
        "plot": png.name,
    }
    (out / "sweep.json").write_text(json.dumps(doc, indent=1))
    lines = [
        f"# Car-park distraction sweep, preset `{preset}`",
        "",
        f"Levels: {', '.join(f'`{n}`' for n in docs)}"
        + (f" (reused, finished earlier in this folder: {', '.join(reused)})" if reused else "")
        + f". Plot: `{png.name}`; every figure: `sweep.json`.",
        "Rows: the experiment's models on the frames as rendered, and the reference (the "
        "non-blind encoder + head trained and tested on frames with every car inpainted by "
        "Telea from its true mask). Car sensitivity: median change of the predicted pose "
        "between D1T1 and D1T3 (the same views, only the cars differ), in brackets its ratio "
        "to the non-blind row's.",
        "",
    ]
    for name, d in docs.items():
        lines += _level_table(name, d, figs[name])
    (out / "report.md").write_text("\n".join(lines))
    return doc
