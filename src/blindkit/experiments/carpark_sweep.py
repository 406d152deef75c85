"""The distraction sweep of ``blindkit experiment carpark --sweep``: one experiment per level.

``blindkit experiment carpark --preset fast --sweep today,busy,full --seeds 2 --out DIR``
renders each level's data (:class:`~blindkit.sim.carpark.distraction.Distraction`, applied to
every run and to the encoders' pretraining split), runs the whole preset on it in
``DIR/<level>/`` (:func:`~blindkit.experiments.carpark.run_experiment`, its own
``results.md``), and writes the sweep's report: one table per level in ``DIR/report.md``, every
figure in ``DIR/sweep.json`` and the plot ``DIR/sweep.png``
(:mod:`blindkit.experiments.carpark_sweep_report`).

A level whose ``DIR/<level>/results.json`` is finished with the same preset, seed and level is
reused, not retrained, so a sweep can be grown over sessions (``--sweep today,busy`` today,
``--sweep today,busy,full`` tomorrow). One finished with other settings is refused (the key is
named); a level that was stopped before its ``results.json`` is run again from nothing.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from blindkit.errors import BlindkitError
from blindkit.experiments.carpark import run_experiment
from blindkit.experiments.carpark_presets import Preset
from blindkit.experiments.carpark_stages import log_stage
from blindkit.experiments.carpark_sweep_report import write_sweep
from blindkit.sim.carpark.distraction import Distraction, level

__all__ = ["SweepError", "parse_levels", "run_sweep"]


class SweepError(BlindkitError, ValueError):
    """A sweep's levels are not valid, or a finished level in its folder does not match."""


def parse_levels(text: str) -> list[Distraction]:
    """``"today,busy,full"`` as levels; raises :class:`SweepError` naming a bad or repeated one."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise SweepError("--sweep: name one or more distraction levels, e.g. today,busy,full")
    dup = [n for i, n in enumerate(names) if n in names[:i]]
    if dup:
        raise SweepError(f"--sweep: level {dup[0]!r} is named twice")
    out = []
    for n in names:
        try:
            out.append(level(n))
        except ValueError as exc:
            raise SweepError(f"--sweep: {exc}") from exc
    return out


def _finished(folder: Path, p: Preset, seed: int, d: Distraction) -> dict[str, Any] | None:
    """The level's ``results.json`` when it is finished with these settings (``None``: not yet).

    Raises:
        SweepError: it is finished with another preset, seed or level (names the key).
    """
    path = folder / "results.json"
    if not path.is_file():
        return None
    try:
        doc: dict[str, Any] = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SweepError(f"{path}: cannot read ({exc})".splitlines()[0]) from exc
    # As results.json holds them (tuples as lists).
    want = json.loads(json.dumps({"preset": asdict(p), "seed": seed, "distraction": asdict(d)}))
    for key, value in want.items():
        have = doc.get(key)
        if isinstance(value, dict) and isinstance(have, dict):
            diff = sorted(k for k in set(value) | set(have) if value.get(k) != have.get(k))
            if diff:
                raise SweepError(
                    f"{path}: finished with another {key} ({', '.join(diff)} differ); "
                    "choose another --out or remove that level's folder"
                )
        elif have != value:
            raise SweepError(
                f"{path}: finished with another {key} ({have!r}, not {value!r}); "
                "choose another --out or remove that level's folder"
            )
    return doc


def run_sweep(out: Path, p: Preset, levels: Sequence[Distraction], seed: int = 0) -> dict[str, Any]:
    """Run (or reuse) the preset at every level, then write the sweep's report.

    Args:
        out: the sweep's folder (one sub-folder per level).
        p: the preset (``p.seeds`` training seeds per level).
        levels: the levels, in the order of the tables (least distracting first).
        seed: seed of every level's data and of its first training.

    Returns:
        ``sweep.json``'s document.

    Raises:
        SweepError: no level, or a finished level's folder holds other settings.
    """
    if not levels:
        raise SweepError("--sweep: name one or more distraction levels")
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    docs: dict[str, dict[str, Any]] = {}
    reused: list[str] = []
    for d in levels:
        folder = out / d.name
        doc = _finished(folder, p, seed, d)
        if doc is None:
            log_stage(f"sweep: level {d.name} ({asdict(d)})", t0)
            doc = run_experiment(folder, p, seed, distraction=d)
        else:
            log_stage(f"sweep: level {d.name} is finished in {folder}: reused", t0)
            reused.append(d.name)
        docs[d.name] = doc
    return write_sweep(out, docs, reused)
