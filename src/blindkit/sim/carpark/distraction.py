"""How much the parked cars distract: named levels of the car-park experiment, and their measure.

A :class:`Distraction` sets the car settings of a :class:`CarparkData` at once: how many
bays are full (``occupancy``), how much changes between the runs of a day (``churn``), and how
much of the frame the cars cover (bays along the outer walls, car size, camera height).
:func:`car_fraction` and :func:`changed_fraction` measure what a written data set really shows,
from its ``instances.json`` files (no re-render).

**The levels** (:data:`LEVELS`), set from what real car parks look like on 2026-12-24, before
any model was trained on them. The car sizes stay real in every level (``car_scale`` 1: the
body styles of ``CAR_SHAPES`` are 4.0-5.0 m long, 1.75-1.95 m wide and 1.5-2.0 m tall,
4.5 x 1.8 x 1.6 m on the fleet-weighted average, which is what European cars measure):

* ``today``: the simulator as it always was, bit for bit: 75 % of the 64 bays of a floor
  taken, 10 % of a day's cars different in each run, the vehicle's own rig (cameras 1.45-1.5 m
  over the road, a roof-height camera on a car). About 6 % of the centre camera's pixels are
  car (``docs/localisation.md``).
* ``busy``: a weekday in a town-centre car park. Parking studies take about 85 % as a car
  park's practical capacity, and a busy weekday runs at or over it (0.9); drivers use every
  place along the walls (the ends of the outer rows, :attr:`CarparkLayout.wall_bays`, 76
  bays a floor).
  Visits of a few hours turn a car park over several times a day, so two passes an hour or two
  apart see about a fifth of the cars changed: ``churn`` 0.2. Same vehicle rig.
* ``full``: a full car park seen along its aisles from the paper's vehicle (its own rig).
  Occupancy 0.97 (a floor's occupancy is drawn around it and clipped at 1: a few bays stay
  empty, as in a car park signed *full*) and the wall bays. A full car park is full because
  its cars stay (commuters, all day), so ``churn`` 0.1.
* ``full-robot``: ``full`` seen from a small ground robot, all cameras at 0.6 m, the height
  at which sidewalk delivery robots and quadrupeds carry theirs (bodies 0.5-0.7 m tall).

**What they measure** (:func:`car_fraction` on the written runs D1T2 / D1T1 / D1T3c1r1 / D2T1:
six floors, 64 px, a frame every 2 m, seed 0; ``centre`` is the rig's widest camera, 100
degrees): ``today`` 6.0-6.2 % of the centre camera's pixels are car (the ``small`` run
measured 6.1 %), ``busy`` 7.2-7.5 %, ``full`` 7.5-7.9 %, ``full-robot`` 6.9-7.3 %; the left
and right cameras (50 degrees, turned 15 degrees outwards) 7.5-9.7 %, 10.7-11.9 %,
11.0-12.6 % and 10.0-11.5 %. Real sizes do not reach a third of the frame: from the middle
of a 6 m aisle the rows of car fronts 3.3-3.6 m to each side fill at most a wedge on each
side of the square 100-degree frame (the median frame of ``full`` 9 %, the fullest 12 %);
the ceiling and the floor take the rest, and a lower camera only moves the wedge up (a car's
angular height is its height over its distance, whatever the camera's height).

Every level but ``today`` keeps the occupancy of a day's runs steady (``steady_occupancy``):
the simulator's original arrival rate, which ``today`` keeps bit for bit, would fill every bay
of the perturbed runs (D1T1, D1T2, D2T1) of ``busy`` and ``full`` and leave their occupancy
meaningless.

``churn`` acts on the same-day runs that keep the day's cars (D1T1 against the training run
D1T2); a run with its own churn (``D1T3c1r1``: every car redrawn) keeps it in every level.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from pycocotools import mask as mask_utils

from blindkit.sim.carpark.scene import SimError
from blindkit.sim.carpark.writer import CarparkData

__all__ = [
    "LEVELS",
    "Distraction",
    "car_fraction",
    "changed_fraction",
    "level",
    "new_car_fraction",
]


@dataclass(frozen=True)
class Distraction:
    """How much the cars distract: a named level of the experiment.

    Args:
        name: the level's name (a key of :data:`LEVELS` for the shipped ones).
        occupancy: mean fraction of bays with a car.
        churn: fraction of a day's cars that differ in each run (a run's own churn, such as
            D1T3's ``c1``, still wins).
        wall_bays: bays along the outer walls too (the ends of the outer rows).
        car_scale: car size multiplier; 1 is the real sizes (4.5 x 1.8 x 1.6 m on average).
        camera_height: metres above the road of every camera; ``None``: the rig's own (1.45 m,
            the centre camera 1.5 m).
        steady_occupancy: a run's arriving cars keep the day's occupancy. ``False`` is the
            simulator's original rate (kept by ``today``, bit for bit), which lets the
            same-day runs grow fuller (0.75 -> 0.77) and fills every bay of a busier car park.
    """

    name: str = "today"
    occupancy: float = 0.75
    churn: float = 0.1
    wall_bays: bool = False
    car_scale: float = 1.0
    camera_height: float | None = None
    steady_occupancy: bool = False

    def __post_init__(self) -> None:
        CarparkData(  # the data set's checks, one message per key
            occupancy=self.occupancy,
            churn=self.churn,
            car_scale=self.car_scale,
            camera_height=self.camera_height,
        )

    def apply(self, data: CarparkData) -> CarparkData:
        """A copy of ``data`` with this level's car settings (the rest untouched)."""
        return replace(
            data,
            occupancy=self.occupancy,
            churn=self.churn,
            wall_bays=self.wall_bays,
            car_scale=self.car_scale,
            camera_height=self.camera_height,
            steady_occupancy=self.steady_occupancy,
        )


#: The shipped levels, from the least to the most distracting (reasons: module docstring).
LEVELS: dict[str, Distraction] = {
    d.name: d
    for d in (
        Distraction("today"),
        Distraction("busy", occupancy=0.9, churn=0.2, wall_bays=True, steady_occupancy=True),
        Distraction("full", occupancy=0.97, churn=0.1, wall_bays=True, steady_occupancy=True),
        Distraction(
            "full-robot",
            occupancy=0.97,
            churn=0.1,
            wall_bays=True,
            camera_height=0.6,
            steady_occupancy=True,
        ),
    )
}


def level(name: str) -> Distraction:
    """The level called ``name``; raises :class:`SimError` listing :data:`LEVELS` otherwise."""
    if name not in LEVELS:
        raise SimError(f"unknown distraction level {name!r}; the levels are {', '.join(LEVELS)}")
    return LEVELS[name]


def _instances(run_dir: Path, camera: str) -> dict[str, Any]:
    path = Path(run_dir) / camera / "instances.json"
    if not path.is_file():
        raise SimError(f"{path}: no such file; is {run_dir} a written run with camera {camera!r}?")
    try:
        doc: dict[str, Any] = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise SimError(f"{path}: not valid JSON ({exc})") from exc
    return doc


def _track_maps(doc: dict[str, Any]) -> dict[str, np.ndarray]:
    """Per image file name, an ``(H, W)`` int64 map of the car's ``track_id`` (0: no car)."""
    out: dict[str, np.ndarray] = {}
    by_id: dict[int, np.ndarray] = {}
    for img in doc["images"]:
        m = np.zeros((int(img["height"]), int(img["width"])), dtype=np.int64)
        out[img["file_name"]] = by_id[int(img["id"])] = m
    for ann in doc["annotations"]:
        seg = ann["segmentation"]
        rle = {"size": seg["size"], "counts": seg["counts"].encode("ascii")}
        mask = mask_utils.decode(rle).astype(bool)
        by_id[int(ann["image_id"])][mask] = int(ann["track_id"])
    return out


def car_fraction(run_dir: Path, camera: str) -> float:
    """The mean fraction of pixels that are car over a written run's frames of ``camera``.

    Read from ``run_dir/<camera>/instances.json`` (every frame is an image entry there, with or
    without cars). The writer leaves out instances under 4 pixels, so specks of a distant car
    are not counted.
    """
    doc = _instances(run_dir, camera)
    if not doc["images"]:
        raise SimError(f"{Path(run_dir) / camera}: the run has no frames")
    total = sum(int(img["height"]) * int(img["width"]) for img in doc["images"])
    car = 0
    for m in _track_maps(doc).values():
        car += int((m > 0).sum())
    return car / total


def _poses(run_dir: Path, camera: str) -> list[list[str]]:
    path = Path(run_dir) / camera / "poses.csv"
    if not path.is_file():
        raise SimError(f"{path}: no such file; is {run_dir} a written run with camera {camera!r}?")
    with path.open(newline="") as fh:
        return list(csv.reader(fh))[1:]


def changed_fraction(run_a: Path, run_b: Path, camera: str) -> float:
    """The fraction of pixels whose car content differs between two runs of the same views.

    A pixel has *changed* when it does not show the same car in both runs: a car in one run
    and none in the other, or two different cars (other ``track_id``). Pixels of the same
    car in both, or of no car in either, have not. The fraction is over every pixel of every
    frame (all frames have one size), for runs that drive the same route, such as D1T1 and
    ``D1T3c1r1`` (D1T1's views with every car redrawn: then it is the union of the two runs'
    car masks, less what a car kept in its bay covers in both). Identical runs give 0.

    Raises:
        SimError: the runs do not share their views (other frames or poses); for those, see
            :func:`new_car_fraction`.
    """
    pa, pb = _poses(run_a, camera), _poses(run_b, camera)
    if pa != pb:
        raise SimError(
            f"{run_a} and {run_b} ({camera}) do not share their views (poses.csv differ); "
            "changed_fraction needs one route, e.g. D1T1 and D1T3c1r1"
        )
    ma, mb = _track_maps(_instances(run_a, camera)), _track_maps(_instances(run_b, camera))
    if ma.keys() != mb.keys() or not ma:
        raise SimError(f"{run_a} and {run_b} ({camera}) do not have the same frames")
    changed = sum(int((ma[k] != mb[k]).sum()) for k in ma)
    return changed / sum(m.size for m in ma.values())


def new_car_fraction(run_train: Path, run_test: Path, camera: str) -> float:
    """The mean fraction of ``run_test``'s pixels that show a car ``run_train`` never shows.

    For runs on other routes (the training run D1T2 against D1T1 or D2T1), where pixels do
    not correspond: a car counts as new when its ``track_id`` is in none of the training
    run's frames of ``camera``. Over the same views it is at most :func:`changed_fraction`.
    """
    seen = {int(a["track_id"]) for a in _instances(run_train, camera)["annotations"]}
    maps = _track_maps(_instances(run_test, camera))
    if not maps:
        raise SimError(f"{Path(run_test) / camera}: the run has no frames")
    new = 0
    for m in maps.values():
        new += int(((m > 0) & ~np.isin(m, list(seen))).sum())
    return new / sum(m.size for m in maps.values())
