"""How much of the frame the cars are, and how much of it changes: the figures every table states.

Every results table of ``blindkit experiment carpark`` states, per camera, the measured share
of car pixels in the training run (D1T2) and in each test run, and how much of the frame
changed between them. The measurements are the simulator's, read from the written runs' true
car masks (:mod:`blindkit.sim.carpark.distraction`):

* ``car``: :func:`~blindkit.sim.carpark.distraction.car_fraction`, the mean share of pixels
  that are car, per run;
* ``changed``: :func:`~blindkit.sim.carpark.distraction.changed_fraction` between D1T1 and
  D1T3 (the same views, every car redrawn): the share of pixels that do not show the same car
  in both;
* ``new``: :func:`~blindkit.sim.carpark.distraction.new_car_fraction` from the training run to
  each test run (other routes, so pixels do not correspond): the share of the test run's
  pixels that show a car the training run never shows.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from blindkit.sim.carpark.distraction import car_fraction, changed_fraction, new_car_fraction

__all__ = ["CHANGED", "TESTS", "TRAIN", "frame_fractions"]

#: The training run of the cross-run tables and their test runs.
TRAIN = "D1T2"
TESTS = ("D1T1", "D1T3", "D2T1")
#: The two runs of the same views whose pixel-wise changed fraction each table states.
CHANGED = ("D1T1", "D1T3")


def frame_fractions(root: Path, cameras: Sequence[str]) -> dict[str, Any]:
    """The car, changed and new-car fractions of a data folder, per camera.

    Args:
        root: the data (``out/data/crossrun`` or ``crossfloor``), one folder per run.
        cameras: the cameras to measure.

    Returns:
        ``{"car": {camera: {run: f}}, "changed": {camera: {"D1T1/D1T3": f}},
        "new": {camera: {"D1T2/<run>": f}}}``, fractions of the pixels rounded to 1e-5.
    """
    out: dict[str, Any] = {"car": {}, "changed": {}, "new": {}}
    for cam in cameras:
        out["car"][cam] = {r: round(car_fraction(root / r, cam), 5) for r in (TRAIN, *TESTS)}
        a, b = CHANGED
        out["changed"][cam] = {f"{a}/{b}": round(changed_fraction(root / a, root / b, cam), 5)}
        out["new"][cam] = {
            f"{TRAIN}/{r}": round(new_car_fraction(root / TRAIN, root / r, cam), 5) for r in TESTS
        }
    return out
