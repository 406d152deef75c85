"""Parked cars, the distractors: body shapes built from boxes, a colour palette, bay occupancy.

A *day* draws which bays are occupied and by which car; a *run* on that day perturbs it
(a fraction ``churn`` of the cars leave, about as many arrive), so two runs of one day share
most cars while another day shares none. All draws come from :class:`random.Random` seeded by
:func:`derive_seed`, so a configuration is a pure function of its seeds.
"""

from __future__ import annotations

import hashlib
import random
from dataclasses import dataclass, replace

from blindkit.sim.carpark.layout import Box, CarparkLayout, Material

__all__ = [
    "CAR_SHAPES",
    "PALETTE",
    "CarShape",
    "ParkedCar",
    "car_boxes",
    "derive_seed",
    "draw_parking",
    "perturb_parking",
]


def derive_seed(*parts: int | str) -> int:
    """A stable 63-bit seed from ``parts`` (unlike ``hash()``, the same in every process)."""
    digest = hashlib.blake2b("/".join(map(str, parts)).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 1


@dataclass(frozen=True)
class CarShape:
    """A body style: a body box, a glass cabin, a roof and two axles (metres).

    ``cabin`` is the ``(start, end)`` of the cabin along the car from its rear; ``van`` shapes
    have a tall cargo box over the rear part instead of a roof.
    """

    name: str
    length: float
    width: float
    body_z: tuple[float, float]
    cabin: tuple[float, float]
    cabin_top: float
    weight: float
    van: bool = False


CAR_SHAPES: tuple[CarShape, ...] = (
    CarShape("saloon", 4.6, 1.80, (0.28, 0.95), (1.30, 3.40), 1.42, 0.30),
    CarShape("hatchback", 4.0, 1.75, (0.28, 0.95), (0.25, 2.70), 1.48, 0.30),
    CarShape("suv", 4.7, 1.90, (0.38, 1.10), (0.40, 3.50), 1.72, 0.25),
    CarShape("estate", 4.8, 1.80, (0.30, 0.95), (0.30, 3.30), 1.45, 0.08),
    CarShape("van", 5.0, 1.95, (0.30, 1.00), (3.80, 4.50), 1.80, 0.07, van=True),
)

#: ``(name, linear RGB, share)``: roughly the colour shares of European car fleets.
PALETTE: tuple[tuple[str, tuple[float, float, float], float], ...] = (
    ("white", (0.88, 0.88, 0.86), 0.24),
    ("black", (0.04, 0.04, 0.05), 0.19),
    ("grey", (0.30, 0.31, 0.33), 0.16),
    ("silver", (0.60, 0.61, 0.63), 0.12),
    ("blue", (0.08, 0.16, 0.45), 0.09),
    ("red", (0.55, 0.05, 0.04), 0.08),
    ("dark blue", (0.04, 0.06, 0.18), 0.04),
    ("beige", (0.58, 0.50, 0.36), 0.03),
    ("green", (0.07, 0.22, 0.11), 0.02),
    ("yellow", (0.80, 0.62, 0.06), 0.015),
    ("orange", (0.80, 0.32, 0.05), 0.015),
)


@dataclass(frozen=True)
class ParkedCar:
    """One car in a bay of floor ``floor``.

    Attributes:
        floor: storey.
        row: bay row index (0 south ... 3 north).
        bay: bay index in the row (0 west).
        shape: index into :data:`CAR_SHAPES`.
        colour: linear RGB body colour.
        nose_in: parked front first (nose towards the back of the bay).
        dx: lateral offset in the bay (m).
        gap: distance of the car from the back of the bay (m).
        uid: identity, stable across the runs that share this car.
    """

    floor: int
    row: int
    bay: int
    shape: int
    colour: tuple[float, float, float]
    nose_in: bool
    dx: float
    gap: float
    uid: int


def _draw_car(rng: random.Random, floor: int, row: int, bay: int, uid: int) -> ParkedCar:
    shape = rng.choices(range(len(CAR_SHAPES)), [s.weight for s in CAR_SHAPES])[0]
    _, rgb, _ = rng.choices(PALETTE, [p[2] for p in PALETTE])[0]
    gain = rng.uniform(0.88, 1.12)
    colour = (min(1.0, rgb[0] * gain), min(1.0, rgb[1] * gain), min(1.0, rgb[2] * gain))
    return ParkedCar(
        floor=floor,
        row=row,
        bay=bay,
        shape=shape,
        colour=colour,
        nose_in=rng.random() < 0.6,
        dx=rng.uniform(-0.1, 0.1),
        gap=rng.uniform(0.15, 0.45),
        uid=uid,
    )


def draw_parking(
    layout: CarparkLayout,
    seed: int,
    occupancy: float = 0.75,
    floor_spread: float = 0.08,
    wall_bays: bool = False,
) -> list[ParkedCar]:
    """The cars of one day: each floor gets an occupancy near ``occupancy``.

    Args:
        layout: the car park.
        seed: the day's seed.
        occupancy: mean fraction of occupied bays.
        floor_spread: standard deviation of the per-floor occupancy.
        wall_bays: park in :attr:`CarparkLayout.wall_bays` too (drawn after each floor's
            four rows, so ``False`` draws exactly what it always drew).
    """
    if not 0.0 <= occupancy <= 1.0:
        raise ValueError(f"occupancy must be in [0, 1], got {occupancy}")
    rng = random.Random(seed)
    cars: list[ParkedCar] = []
    for k in range(layout.floors):
        occ = min(1.0, max(0.0, rng.gauss(occupancy, floor_spread)))
        for row, bay in layout.bay_slots(wall_bays):
            if rng.random() < occ:
                cars.append(_draw_car(rng, k, row, bay, rng.getrandbits(48)))
    return cars


def perturb_parking(
    layout: CarparkLayout,
    cars: list[ParkedCar],
    seed: int,
    churn: float = 0.1,
    wall_bays: bool = False,
    steady: bool = False,
) -> list[ParkedCar]:
    """A run's cars: each car leaves with probability ``churn``.

    Empty bays fill at the rate that keeps the occupancy steady. Cars that stay keep their
    identity and place (a car that left may be replaced in the same bay by a new one).
    ``wall_bays`` must be what the day's :func:`draw_parking` used.

    ``steady`` picks the arrival rate. ``False`` (the original) fills a bay with probability
    ``churn * occ / (1 - occ)``, which counts only the day's empty bays but also refills the
    ones just left, so the occupancy grows: 0.75 becomes 0.77 at a churn of 0.1, and from 0.9
    at a churn of 0.2 every bay fills. ``True`` uses ``churn * occ / (1 - occ + churn * occ)``,
    which keeps the expected occupancy at the day's.
    """
    if not 0.0 <= churn <= 1.0:
        raise ValueError(f"churn must be in [0, 1], got {churn}")
    rng = random.Random(seed)
    by_bay = {(c.floor, c.row, c.bay): c for c in cars}
    slots = layout.bay_slots(wall_bays)
    n_bays = layout.floors * len(slots)
    occ = len(cars) / max(1, n_bays)
    free = 1.0 - occ + (churn * occ if steady else 0.0)
    arrive = churn * occ / max(1e-6, free)
    out: list[ParkedCar] = []
    for k in range(layout.floors):
        for row, bay in slots:
            car = by_bay.get((k, row, bay))
            if car is not None:
                if rng.random() >= churn:
                    # A driver who stays may still have been out and back: small shifts.
                    out.append(replace(car, dx=car.dx + rng.gauss(0.0, 0.01)))
                    continue
                car = None
            if rng.random() < arrive:
                out.append(_draw_car(rng, k, row, bay, rng.getrandbits(48)))
    return out


def car_boxes(
    layout: CarparkLayout, car: ParkedCar, instance: int, scale: float = 1.0
) -> list[Box]:
    """The boxes of one parked car (body, cabin glass, roof or cargo box, two axles).

    Args:
        layout: the car park.
        car: the car.
        instance: its instance id in the scene.
        scale: every dimension of the car times ``scale`` (1: the real sizes of
            :data:`CAR_SHAPES`), still ``gap`` from the back of its bay, centred across it.
    """
    k = scale
    b = CAR_SHAPES[car.shape]
    s = replace(
        b,
        length=b.length * k,
        width=b.width * k,
        body_z=(b.body_z[0] * k, b.body_z[1] * k),
        cabin=(b.cabin[0] * k, b.cabin[1] * k),
        cabin_top=b.cabin_top * k,
    )
    y0, y1, side = layout.bay_rows[car.row]
    bx0 = layout.bay_x0 + car.bay * layout.bay_width
    xc = bx0 + layout.bay_width / 2 + car.dx
    z0 = layout.floor_z(car.floor)
    # The back of the bay is away from the aisle: y0 when the aisle is north (side=+1).
    back = y0 + car.gap if side > 0 else y1 - car.gap - s.length
    ys0, ys1 = back, back + s.length
    # Car-local u runs from the car's rear (0) to its front (length).
    front_at_back = car.nose_in
    # Nose-in, the front faces the back of the bay.
    toward_back_is_minus_y = side > 0

    def span(u0: float, u1: float) -> tuple[float, float]:
        rear_high = front_at_back == toward_back_is_minus_y  # rear end at ys1
        return (ys1 - u1, ys1 - u0) if rear_high else (ys0 + u0, ys0 + u1)

    hw = s.width / 2
    col, glass, tyre = car.colour, (0.05, 0.06, 0.08), (0.03, 0.03, 0.03)
    out: list[Box] = []

    def add(
        u: tuple[float, float],
        half: float,
        z: tuple[float, float],
        mat: Material,
        c: tuple[float, float, float],
    ) -> None:
        ya, yb = span(*u)
        out.append(
            Box((xc - half, ya, z0 + z[0]), (xc + half, yb, z0 + z[1]), mat, c, instance, car.floor)
        )

    add((0.0, s.length), hw, s.body_z, Material.CAR_BODY, col)
    # Every constant is a length times k (exact for k = 1: today's cars, bit for bit).
    if s.van:
        add((0.0, s.cabin[0]), hw, (s.body_z[1], 2.0 * k), Material.CAR_BODY, col)
        add(s.cabin, hw - 0.06 * k, (s.body_z[1], s.cabin_top), Material.CAR_GLASS, glass)
    else:
        add(s.cabin, hw - 0.08 * k, (s.body_z[1], s.cabin_top), Material.CAR_GLASS, glass)
        add(
            (s.cabin[0] + 0.12 * k, s.cabin[1] - 0.12 * k),
            hw - 0.12 * k,
            (s.cabin_top, s.cabin_top + 0.05 * k),
            Material.CAR_BODY,
            col,
        )
    r = 0.31 * k
    for a in (0.85 * k, s.length - 0.9 * k):
        add((a - r, a + r), hw + 0.015 * k, (0.0, 2 * r), Material.TYRE, tyre)
    return out
