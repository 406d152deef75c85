"""Pool finished car-park experiments into one report: replicates on their own data.

``blindkit experiment carpark --seeds N`` renders the data once and trains N seeds on it, so
its spread is that of the training alone. Runs started with different ``--seed`` values
render different data (other cars, routes and noise) as well; pooling them
(``blindkit experiment carpark --merge A,B,C --out DIR``) gives every cell a mean and
standard deviation over whole replicates, through the same report as one run
(:func:`~blindkit.experiments.carpark_report.write_report`). Nothing is trained or read but
each folder's ``results.json``.

Example:
    >>> from blindkit.experiments.carpark_merge import merge_runs
    >>> # merge_runs(Path("runs/cp_merged"), [Path("runs/cp_s0"), Path("runs/cp_s1")])
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from blindkit.experiments.carpark_report import write_report
from blindkit.experiments.carpark_stats import aggregate

__all__ = ["merge_runs"]

_NEEDED = ("per_seed", "preset", "seeds", "seed", "timings_s")


def _read(folder: Path) -> dict[str, Any]:
    path = folder / "results.json"
    if not path.is_file():
        raise ValueError(
            f"{path} does not exist: {folder} is not a finished `blindkit experiment carpark` "
            "folder"
        )
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read {path}: {exc}") from exc
    missing = [k for k in _NEEDED if not isinstance(doc, dict) or k not in doc]
    if missing:
        raise ValueError(f"{path} has no {', '.join(missing)} (not a car-park results file?)")
    return doc


def merge_runs(out: Path, runs: Sequence[Path]) -> dict[str, Any]:
    """Write one report over the seeds of every folder in ``runs``; returns its JSON document.

    Args:
        out: the folder of the pooled ``results.md`` / ``results.json`` (no plots: each
            replicate's trajectory plots stay in its own folder).
        runs: two or more finished experiment folders of one preset.

    Raises:
        ValueError: fewer than two folders, a folder named twice, a folder without a
            readable ``results.json``, presets that differ (the field is named), or seeds
            whose tables differ in shape (the key is named).
    """
    folders = [Path(r) for r in runs]
    if len(folders) < 2:
        raise ValueError(f"--merge needs two or more experiment folders, got {len(folders)}")
    seen: dict[Path, Path] = {}
    for f in folders:
        key = f.resolve()
        if key in seen:
            raise ValueError(f"{f} is named twice in --merge (also as {seen[key]})")
        seen[key] = f
    docs = [_read(f) for f in folders]
    first = docs[0]["preset"]
    for f, d in zip(folders[1:], docs[1:], strict=True):
        fields = sorted(set(first) | set(d["preset"]))
        diff = [k for k in fields if k != "seeds" and first.get(k) != d["preset"].get(k)]
        if diff:
            raise ValueError(
                f"{f / 'results.json'}: its preset differs from {folders[0] / 'results.json'} "
                f"in {', '.join(diff)}; only runs of one protocol can be pooled"
            )
    per_seed = [s for d in docs for s in d["per_seed"]]
    try:
        mean, sd = aggregate(per_seed)
    except ValueError as exc:
        raise ValueError(f"the folders' tables differ: {exc}") from exc
    replicates = [
        {"folder": str(f), "data_seed": d["seed"], "seeds": d["seeds"], "date": d.get("date")}
        for f, d in zip(folders, docs, strict=True)
    ]
    machines = list(dict.fromkeys(str(d.get("machine", "?")) for d in docs))
    meta = {
        "preset": {**first, "seeds": len(per_seed)},
        "seed": docs[0]["seed"],
        "seeds": [s for d in docs for s in d["seeds"]],
        "timings_s": {
            "total": round(sum(float(d["timings_s"].get("total", 0.0)) for d in docs), 1),
            **{f"total_{i}": d["timings_s"].get("total") for i, d in enumerate(docs)},
        },
        "reused": [],
        "machine": "; ".join(machines),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "frames": docs[0].get("frames", {}),
        "replicates": replicates,
        **_mean_fractions(docs),
    }
    spread = sd if len(per_seed) > 1 else None
    out.mkdir(parents=True, exist_ok=True)
    return write_report(out, mean, {}, meta, spread=spread, per_seed=per_seed)


def _mean_fractions(docs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The replicates' measured car fractions, averaged (each replicate has its own data).

    Only where every replicate measured them alike (runs from before issue 26 have none).
    """
    out: dict[str, Any] = {}
    for key in ("fractions", "fractions_crossfloor"):
        found = [d.get(key) for d in docs]
        if all(isinstance(f, dict) for f in found):
            try:
                out[key] = aggregate(found)[0]  # type: ignore[arg-type]
            except ValueError:
                continue
    return out
