"""A car park on one day, as tensors the renderer reads: boxes, slabs, ramps and lamps.

:func:`run_scene` builds the scene of a named run (``"D1T2"``: day 1, trial 2): the day draws
the parked cars and the lighting, the trial perturbs the cars. Everything is a function of
``(seed, day, trial)``.
"""

from __future__ import annotations

import copy
import random
import re
from dataclasses import dataclass, field, replace

import torch
from torch import Tensor

from blindkit.errors import BlindkitError
from blindkit.sim.carpark.cars import (
    ParkedCar,
    car_boxes,
    derive_seed,
    draw_parking,
    perturb_parking,
)
from blindkit.sim.carpark.layout import Box, CarparkLayout, Material, static_geometry

__all__ = [
    "FLOOR_CUE_COLOURS",
    "Lighting",
    "RunSpec",
    "Scene",
    "SimError",
    "build_scene",
    "day_lighting",
    "run_scene",
]

#: Colour-coded levels (a common car-park convention), used when ``floor_cues`` is on.
FLOOR_CUE_COLOURS: tuple[tuple[float, float, float], ...] = (
    (0.10, 0.30, 0.75), (0.10, 0.55, 0.20), (0.85, 0.45, 0.05), (0.50, 0.15, 0.60),
    (0.75, 0.10, 0.10), (0.05, 0.55, 0.55), (0.70, 0.65, 0.10), (0.45, 0.30, 0.15),
)  # fmt: skip


class SimError(BlindkitError, ValueError):
    """Bad simulator input (a malformed run name, an unknown camera, a bad option)."""


@dataclass(frozen=True)
class Lighting:
    """A day's light.

    Args:
        ambient: uniform ambient irradiance.
        daylight: extra irradiance through the wall openings (decays inwards).
        lamp_intensity: ceiling lamp strength.
        lamp_colour: ceiling lamp colour (linear RGB).
        lamps_off: fraction of the ceiling lamps that are off.
        sky_colour: colour seen through the openings.
        fog_density: distance fog per metre (0 disables).
        fog_colour: fog colour.
        exposure: tone-mapping exposure.
    """

    ambient: float = 0.14
    daylight: float = 0.3
    lamp_intensity: float = 1.0
    lamp_colour: tuple[float, float, float] = (1.0, 0.96, 0.88)
    lamps_off: float = 0.0
    sky_colour: tuple[float, float, float] = (0.80, 0.86, 0.95)
    fog_density: float = 0.0
    fog_colour: tuple[float, float, float] = (0.45, 0.46, 0.48)
    exposure: float = 1.0


def day_lighting(seed: int, fog: float = 0.0) -> Lighting:
    """A random day's lighting: lamp colour and strength, daylight, a few lamps off."""
    rng = random.Random(seed)
    warm = rng.uniform(0.0, 1.0)
    lamp = (1.0, 0.93 + 0.06 * (1 - warm), 0.78 + 0.2 * (1 - warm))
    sky = rng.choice([(0.80, 0.86, 0.95), (0.70, 0.72, 0.75), (0.95, 0.85, 0.70)])
    return Lighting(
        ambient=rng.uniform(0.10, 0.18),
        daylight=rng.uniform(0.15, 0.45),
        lamp_intensity=rng.uniform(0.8, 1.2),
        lamp_colour=lamp,
        lamps_off=rng.uniform(0.0, 0.15),
        sky_colour=sky,
        fog_density=fog,
        exposure=rng.uniform(0.9, 1.15),
    )


_RUN_RE = re.compile(r"^D(\d+)T(\d+)(?:c(\d+(?:\.\d*)?|\.\d+))?(?:r(\d+))?$")


@dataclass(frozen=True)
class RunSpec:
    """A capture: day ``day``, trajectory ``trial`` (named ``D<day>T<trial>`` as in the paper).

    Two optional overrides isolate the parked cars as the only thing that changes:

    * ``churn``: this run's fraction of changed cars instead of the data set's (``1`` redraws
      every car of the day: the same light and structure, none of the other runs' cars);
    * ``route``: drive the route (and sensor noise) of trial ``route`` of the same day, so
      ``RunSpec(1, 3, churn=1.0, route=1)`` renders D1T1's very views with other cars.

    Written ``D<day>T<trial>[c<churn>][r<route>]``, e.g. ``D1T3c1r1``. The run's folder is
    :attr:`name` (``D1T3``); the overrides are recorded in ``carpark.json``.
    """

    day: int
    trial: int
    churn: float | None = None
    route: int | None = None

    def __post_init__(self) -> None:
        if self.churn is not None and not 0.0 <= self.churn <= 1.0:
            raise SimError(f"run {self.text}: churn must be in [0, 1], got {self.churn}")

    @property
    def name(self) -> str:
        """``D<day>T<trial>``: the run's folder and label."""
        return f"D{self.day}T{self.trial}"

    @property
    def route_name(self) -> str:
        """The run whose route and sensor noise this run uses (itself unless ``route``)."""
        return f"D{self.day}T{self.trial if self.route is None else self.route}"

    @property
    def text(self) -> str:
        """The full spelling, overrides included (``D1T3c1r1``); :meth:`parse` reads it back."""
        churn = "" if self.churn is None else f"c{self.churn:g}"
        route = "" if self.route is None else f"r{self.route}"
        return f"{self.name}{churn}{route}"

    @classmethod
    def parse(cls, name: str) -> RunSpec:
        """Read ``"D1T2"`` or ``"D1T3c1r1"``; raises :class:`SimError` naming the bad value."""
        m = _RUN_RE.match(name.strip())
        if m is None:
            raise SimError(
                f"run name {name!r} is not of the form D<day>T<trial>[c<churn>][r<route>], "
                "e.g. D1T2 or D1T3c1r1"
            )
        churn = float(m.group(3)) if m.group(3) is not None else None
        route = int(m.group(4)) if m.group(4) is not None else None
        return cls(int(m.group(1)), int(m.group(2)), churn, route)


@dataclass
class Scene:
    """Tensors of one scene (building frame). Build with :func:`build_scene` or :func:`run_scene`.

    Boxes: ``box_lo``/``box_hi`` ``(N, 3)``, ``box_mat`` ``(N,)`` :class:`Material`,
    ``box_col`` ``(N, 3)``, ``box_inst`` ``(N,)`` car instance (0: structure),
    ``box_floor`` ``(N,)``, ``box_near`` ``(N,)`` near the ramp zone (so seen from the
    adjacent floors). Lamps: ``lamp_pos`` ``(L, 3)``, ``lamp_on``, ``lamp_floor``.
    ``cue_col`` ``(floors, 3)``: per-floor paint, or ``None`` without floor cues.
    ``car_uid`` maps an instance id to the car's identity (shared by runs of one day).
    Slabs and ramps are planes that the renderer derives from ``layout``.
    """

    layout: CarparkLayout
    lighting: Lighting
    box_lo: Tensor
    box_hi: Tensor
    box_mat: Tensor
    box_col: Tensor
    box_inst: Tensor
    box_floor: Tensor
    box_near: Tensor
    lamp_pos: Tensor
    lamp_on: Tensor
    lamp_floor: Tensor
    cue_col: Tensor | None
    car_uid: dict[int, int] = field(default_factory=dict)

    def to(self, device: str | torch.device) -> Scene:
        """A copy with every tensor on ``device``."""
        out = copy.copy(self)
        for k, v in vars(self).items():
            if isinstance(v, Tensor):
                setattr(out, k, v.to(device))
        return out

    @property
    def num_cars(self) -> int:
        """Number of parked cars."""
        return len(self.car_uid)


def _near_ramp(layout: CarparkLayout, b: Box) -> bool:
    rx0, ry0, _, ry1 = layout.ramp_zone
    return b.hi[0] > rx0 - 20.0 and b.hi[1] > ry0 - 8.0 and b.lo[1] < ry1 + 8.0


def build_scene(
    layout: CarparkLayout,
    cars: list[ParkedCar],
    lighting: Lighting,
    floor_cues: bool = False,
    lamp_seed: int = 0,
    car_scale: float = 1.0,
) -> Scene:
    """Assemble the tensors of a scene from the layout, its parked cars and the lighting.

    Args:
        layout: the structure.
        cars: the parked cars (may be empty: the car-free view of the same day).
        lighting: the day's light.
        floor_cues: paint each floor in its own colour (pillar bands, wall stripes).
        lamp_seed: which lamps are off (with ``lighting.lamps_off``).
        car_scale: car size multiplier (1: the real sizes of ``CAR_SHAPES``).
    """
    boxes: list[Box] = []
    for k in range(layout.floors):
        boxes += static_geometry(layout, k)
    rng = random.Random(lamp_seed)
    lamp_pos, lamp_on, lamp_floor = [], [], []
    for i, b in enumerate(boxes):
        if b.material == Material.LIGHT:
            on = rng.random() >= lighting.lamps_off
            c = (1.0, 1.0, 1.0) if on else (0.25, 0.25, 0.25)
            boxes[i] = replace(b, colour=c)
            lamp_pos.append([(b.lo[0] + b.hi[0]) / 2, (b.lo[1] + b.hi[1]) / 2, b.lo[2] - 0.05])
            lamp_on.append(on)
            lamp_floor.append(b.floor)
    uid: dict[int, int] = {}
    for n, car in enumerate(cars, start=1):
        boxes += car_boxes(layout, car, n, car_scale)
        uid[n] = car.uid
    cue = torch.tensor(
        [FLOOR_CUE_COLOURS[k % len(FLOOR_CUE_COLOURS)] for k in range(layout.floors)]
    )
    return Scene(
        layout=layout,
        lighting=lighting,
        box_lo=torch.tensor([b.lo for b in boxes], dtype=torch.float32),
        box_hi=torch.tensor([b.hi for b in boxes], dtype=torch.float32),
        box_mat=torch.tensor([int(b.material) for b in boxes], dtype=torch.long),
        box_col=torch.tensor([b.colour for b in boxes], dtype=torch.float32),
        box_inst=torch.tensor([b.instance for b in boxes], dtype=torch.long),
        box_floor=torch.tensor([b.floor for b in boxes], dtype=torch.long),
        box_near=torch.tensor([_near_ramp(layout, b) for b in boxes], dtype=torch.bool),
        lamp_pos=torch.tensor(lamp_pos, dtype=torch.float32).reshape(-1, 3),
        lamp_on=torch.tensor(lamp_on, dtype=torch.bool),
        lamp_floor=torch.tensor(lamp_floor, dtype=torch.long),
        cue_col=cue if floor_cues else None,
        car_uid=uid,
    )


def run_scene(
    layout: CarparkLayout,
    run: RunSpec | str,
    seed: int = 0,
    occupancy: float = 0.75,
    churn: float = 0.1,
    floor_cues: bool = False,
    fog: float = 0.0,
    cars: bool = True,
    wall_bays: bool = False,
    car_scale: float = 1.0,
    steady_occupancy: bool = False,
) -> Scene:
    """The scene of a run: the day's cars perturbed by the trial, and the day's lighting.

    Args:
        layout: the structure.
        run: ``RunSpec`` or its name (``"D1T2"``).
        seed: base seed of the whole data set.
        occupancy: mean bay occupancy of a day.
        churn: fraction of a day's cars that differ in each run (the run's own ``churn``
            overrides it). A churn of 1 redraws every car at the day's occupancy: the run
            shares no car with the other runs of its day, only their light and structure.
        floor_cues: colour-code the floors.
        fog: fog density per metre.
        cars: ``False`` gives the same scene without any car (x_c of a Siamese pair).
        wall_bays: park in the bays along the outer walls too
            (:attr:`CarparkLayout.wall_bays`).
        car_scale: car size multiplier (1: real sizes, about 4.5 x 1.8 x 1.6 m on average).
        steady_occupancy: a run's arrivals keep the day's occupancy (``perturb_parking``'s
            ``steady``; ``False``, the original rate, fills a busy car park up).
    """
    if not 0.0 < car_scale <= 2.0:
        raise SimError(f"car_scale must be in (0, 2], got {car_scale}")
    spec = RunSpec.parse(run) if isinstance(run, str) else run
    churn = churn if spec.churn is None else spec.churn
    day_seed = derive_seed(seed, "day", spec.day)
    if churn >= 1.0:
        seed_r = derive_seed(day_seed, "redraw", spec.trial)
        parked = draw_parking(layout, seed_r, occupancy, wall_bays=wall_bays)
    else:
        parked = draw_parking(layout, derive_seed(day_seed, "cars"), occupancy, wall_bays=wall_bays)
        seed_t = derive_seed(day_seed, "trial", spec.trial)
        parked = perturb_parking(
            layout, parked, seed_t, churn, wall_bays=wall_bays, steady=steady_occupancy
        )
    light = day_lighting(derive_seed(day_seed, "light"), fog)
    return build_scene(
        layout,
        parked if cars else [],
        light,
        floor_cues=floor_cues,
        lamp_seed=derive_seed(day_seed, "lamps"),
        car_scale=car_scale,
    )
