"""The car park's structure: one floor plan, stacked ``floors`` times.

Building frame (metres): x east along the aisles, y north, z up; floor ``k``'s surface is at
``z = k * floor_height``. The plan (defaults)::

    y=32 +------------------------------------------------------+
         | north bays (16 x 2.5 m)                             | <- wall with openings
    y=27 |.  .  .  .  .  .  pillars  .  .  .  .  .  .           |
         |  aisle 2  (driven west)  <--  <--  <--          exit|  of ramp k-1
    y=21 |      middle bays (back to back)             [core]|R |
    y=16 |.  .  .  .  .  .  pillars  .  .  .  .  .     [core]|A | ramp k: up, northwards
    y=11 |      middle bays                             [core]|M |
         |  aisle 1  (driven east)  -->  -->  -->         entry|P |
    y=5  |.  .  .  .  .  .  pillars                             |
         | south bays                                           |
    y=0  +------------------------------------------------------+
        x=0  (west cross aisle x in [0, 6])            x=47..50 core, 50..56 ramp

Every floor is structurally identical (the paper's premise). Ramps between floors are
stacked in the same plan zone, each rising one storey northwards, so the floor slab has a
hole over the ramp zone and the ceiling of floor ``k`` has one where ramp ``k`` goes up.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from enum import IntEnum

__all__ = ["ZONE_COLOURS", "Box", "CarparkLayout", "Material", "landmarks", "static_geometry"]

#: Paint of the pillar columns' zone bands, west to east (real car parks letter and colour
#: their zones so that drivers find their car; it also makes positions recognisable).
ZONE_COLOURS: tuple[tuple[float, float, float], ...] = (
    (0.80, 0.10, 0.10), (0.10, 0.25, 0.75), (0.85, 0.70, 0.05), (0.10, 0.55, 0.25),
    (0.55, 0.15, 0.60), (0.90, 0.45, 0.05), (0.05, 0.60, 0.65), (0.60, 0.40, 0.20),
)  # fmt: skip


class Material(IntEnum):
    """Surface materials; each has a procedural texture in :mod:`.textures`."""

    SKY = 0
    FLOOR = 1
    CEILING = 2
    WALL = 3
    PILLAR = 4
    BEAM = 5
    LIGHT = 6
    RAMP = 7
    CAR_BODY = 8
    CAR_GLASS = 9
    TYRE = 10
    CORE = 11
    GROUND = 12
    SIGN = 13


@dataclass(frozen=True)
class Box:
    """An axis-aligned box with a material, a colour, a car instance id (0: structure)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    material: Material
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    instance: int = 0
    floor: int = 0


@dataclass(frozen=True)
class CarparkLayout:
    """Dimensions of the car park (metres). The defaults give a 56 x 32 m plan, 64 bays.

    Args:
        floors: number of storeys.
        width: plan size along x.
        depth: plan size along y.
        floor_height: storey height (floor to floor).
        slab: slab thickness; the clear ceiling height is ``floor_height - slab``.
        aisle_y: y of the two aisles' centre lines.
        aisle_width: aisle width.
        cross_aisle: width of the west cross aisle joining the two aisles.
        bay_width: bay width along x.
        bays_per_row: bays in each of the four bay rows.
        pillar_every: bays between pillars.
        pillar_size: pillar side.
        ramp_width: width of the ramp zone at the east end (x in ``[width - ramp_width, width]``).
        core_width: width of the stair core west of the ramp.
        beam_depth: how far beams hang under the ceiling.
        light_spacing: distance between ceiling lights along the aisles.
        wall_openings: outer walls (south, north, east) have openings between a parapet and a
            top band; the west wall is solid.
        wall: thickness of the outer walls.
    """

    floors: int = 6
    width: float = 56.0
    depth: float = 32.0
    floor_height: float = 3.0
    slab: float = 0.3
    aisle_y: tuple[float, float] = (8.0, 24.0)
    aisle_width: float = 6.0
    cross_aisle: float = 6.0
    bay_width: float = 2.5
    bays_per_row: int = 16
    pillar_every: int = 3
    pillar_size: float = 0.5
    ramp_width: float = 6.0
    core_width: float = 3.0
    beam_depth: float = 0.45
    light_spacing: float = 5.0
    wall_openings: bool = True
    wall: float = 0.3

    def __post_init__(self) -> None:
        if self.floors < 1:
            raise ValueError(f"CarparkLayout.floors must be >= 1, got {self.floors}")
        if self.bay_x1 > self.core_x[0]:
            raise ValueError(
                f"{self.bays_per_row} bays of {self.bay_width} m from x={self.bay_x0} do not "
                f"fit west of the core at x={self.core_x[0]}"
            )

    # ------------------------------------------------------------------ derived plan
    @property
    def ceiling(self) -> float:
        """Clear height from a floor to the ceiling above it."""
        return self.floor_height - self.slab

    @property
    def aisles(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``(y0, y1)`` of aisle 1 (south) and aisle 2 (north)."""
        h = self.aisle_width / 2
        return (self.aisle_y[0] - h, self.aisle_y[0] + h), (
            self.aisle_y[1] - h,
            self.aisle_y[1] + h,
        )

    @property
    def bay_rows(self) -> list[tuple[float, float, int]]:
        """``(y0, y1, side)`` of the four bay rows; ``side`` is +1 when the aisle is north."""
        (a0, a1), (b0, b1) = self.aisles
        mid = 0.5 * (a1 + b0)
        return [(0.0, a0, 1), (a1, mid, -1), (mid, b0, 1), (b1, self.depth, -1)]

    @property
    def wall_bays(self) -> list[tuple[int, int]]:
        """``(row, bay)`` of the extra bays along the outer walls (``wall_bays`` data sets).

        The two outer rows already run along the south and north walls but stop at the cross
        aisle and at the core; real car parks use those row ends too. The outer rows are
        extended to the west wall (bay indices ``-1, -2, ...``) and to the east wall (``16,
        17, ...``), as many whole bays as fit. Nothing else fits without changing the
        structure: the west wall borders the driven cross aisle (6 m, no room for a 5 m bay)
        and the east wall the ramp zone and the stair core. The defaults give 2 + 4 bays per
        outer row, 12 per floor (64 -> 76).
        """
        west = int(self.bay_x0 // self.bay_width)
        east = int((self.width - self.bay_x1) // self.bay_width)
        extra = [*range(-west, 0), *range(self.bays_per_row, self.bays_per_row + east)]
        outer = [i for i, (y0, y1, _) in enumerate(self.bay_rows) if y0 == 0.0 or y1 == self.depth]
        return [(row, bay) for row in outer for bay in extra]

    def bay_slots(self, wall_bays: bool = False) -> list[tuple[int, int]]:
        """``(row, bay)`` of one floor's bays: the four rows, then the wall bays if asked."""
        rows = [(r, b) for r in range(len(self.bay_rows)) for b in range(self.bays_per_row)]
        return rows + (self.wall_bays if wall_bays else [])

    @property
    def bay_x0(self) -> float:
        """West end of the bay rows (east edge of the cross aisle)."""
        return self.cross_aisle

    @property
    def bay_x1(self) -> float:
        """East end of the bay rows."""
        return self.bay_x0 + self.bays_per_row * self.bay_width

    @property
    def ramp_zone(self) -> tuple[float, float, float, float]:
        """``(x0, y0, x1, y1)`` of the ramp zone, between the middle bay rows' ends and the wall."""
        (_, a1), (b0, _) = self.aisles
        return (self.width - self.ramp_width, a1, self.width, b0)

    @property
    def core_x(self) -> tuple[float, float]:
        """X range of the stair core."""
        x1 = self.width - self.ramp_width
        return (x1 - self.core_width, x1)

    @property
    def pillar_x(self) -> list[float]:
        """X of the pillar columns (on bay lines every ``pillar_every`` bays)."""
        step = self.pillar_every * self.bay_width
        n = self.bays_per_row // self.pillar_every
        return [self.bay_x0 + i * step for i in range(n + 1)]

    @property
    def pillar_y(self) -> list[float]:
        """Y of the pillar rows: inside the outer rows' front ends, and between the middle rows."""
        (a0, a1), (b0, b1) = self.aisles
        inset = self.pillar_size / 2 + 0.05
        return [a0 - inset, 0.5 * (a1 + b0), b1 + inset]

    @property
    def footprint(self) -> tuple[float, float, float, float]:
        """``(x0, y0, x1, y1)`` of the slabs, outer walls included."""
        t = self.wall
        return (-t, -t, self.width + t, self.depth + t)

    def floor_z(self, k: int) -> float:
        """Height of floor ``k``'s surface."""
        return k * self.floor_height


def _wall_x(
    layout: CarparkLayout, y0: float, y1: float, xs: list[float], k: int, openings: bool
) -> list[Box]:
    """A wall along x between ``y0`` and ``y1`` with pillars at ``xs`` and openings between."""
    z0, ch = layout.floor_z(k), layout.ceiling
    out: list[Box] = []
    if not openings:
        for xa, xb in itertools.pairwise(xs):
            out.append(Box((xa, y0, z0), (xb, y1, z0 + ch), Material.WALL, floor=k))
        return out
    p = layout.pillar_size / 2
    for xa, xb in itertools.pairwise(xs):
        out.append(Box((xa, y0, z0), (xb, y1, z0 + 1.05), Material.WALL, floor=k))
        out.append(Box((xa, y0, z0 + ch - 0.45), (xb, y1, z0 + ch), Material.WALL, floor=k))
    for x in xs:
        xa, xb = max(x - p, xs[0]), min(x + p, xs[-1])
        out.append(Box((xa, y0 - 0.1, z0), (xb, y1 + 0.1, z0 + ch), Material.PILLAR, floor=k))
    return out


def _wall_y(
    layout: CarparkLayout, x0: float, x1: float, ys: list[float], k: int, openings: bool
) -> list[Box]:
    """A wall along y (the same as :func:`_wall_x` with the axes swapped)."""
    swapped = _wall_x(layout, x0, x1, ys, k, openings)
    return [
        Box(
            (b.lo[1], b.lo[0], b.lo[2]),
            (b.hi[1], b.hi[0], b.hi[2]),
            b.material,
            b.colour,
            b.instance,
            b.floor,
        )
        for b in swapped
    ]


def landmarks(layout: CarparkLayout, k: int) -> list[Box]:
    """Static fittings that make places recognisable (identical on every floor).

    Hanging signs over the aisles, red fire points on some pillars, a ticket machine by the
    stair core, and service pipes that run along part of the ceiling. Like the zone colours
    of the pillars (a texture), they stop the plan from repeating every pillar spacing.
    """
    z0, ch, lay = layout.floor_z(k), layout.ceiling, layout
    (a0, a1), (b0, b1) = lay.aisles
    x0 = lay.bay_x0
    out: list[Box] = []
    sign_z = (z0 + ch - 0.95, z0 + ch - 0.55)
    signs = [  # (x, aisle centre, colour): each aisle gets its own sequence
        (x0 + 5.0, lay.aisle_y[0], (0.05, 0.55, 0.20)),
        (x0 + 24.0, lay.aisle_y[0], (0.10, 0.25, 0.80)),
        (x0 + 35.0, lay.aisle_y[0], (0.95, 0.95, 0.95)),
        (x0 + 12.0, lay.aisle_y[1], (0.85, 0.75, 0.05)),
        (x0 + 30.0, lay.aisle_y[1], (0.05, 0.55, 0.20)),
    ]
    for x, y, col in signs:
        out.append(
            Box(
                (x - 0.8, y - 0.05, sign_z[0]),
                (x + 0.8, y + 0.05, sign_z[1]),
                Material.SIGN,
                col,
                floor=k,
            )
        )
    xc = lay.cross_aisle / 2
    ym = 0.5 * (a1 + b0)
    out.append(
        Box(
            (xc - 0.05, ym - 0.8, sign_z[0]),
            (xc + 0.05, ym + 0.8, sign_z[1]),
            Material.SIGN,
            (0.80, 0.10, 0.10),
            floor=k,
        )
    )
    # Fire points: red cabinets on the aisle faces of a few pillars.
    p = lay.pillar_size / 2
    px, py = lay.pillar_x, lay.pillar_y
    for i, j, side in ((1, 0, 1), (4, 0, 1), (2, 2, -1), (5, 2, -1), (3, 1, 1)):
        x, y = px[i], py[j]
        ya, yb = (y + p, y + p + 0.15) if side > 0 else (y - p - 0.15, y - p)
        out.append(
            Box(
                (x - 0.25, ya, z0 + 0.8),
                (x + 0.25, yb, z0 + 1.5),
                Material.SIGN,
                (0.75, 0.05, 0.04),
                floor=k,
            )
        )
    # A ticket machine beside the stair core, on the aisle-1 side.
    cx0 = lay.core_x[0]
    out.append(
        Box(
            (cx0 - 1.4, a1 + 0.1, z0),
            (cx0 - 0.8, a1 + 0.6, z0 + 1.7),
            Material.SIGN,
            (0.15, 0.30, 0.55),
            floor=k,
        )
    )
    # Service pipes along part of the ceiling (their ends are landmarks too).
    pz = (z0 + ch - 0.35, z0 + ch - 0.2)
    out.append(
        Box((0.5, a0 - 1.2, pz[0]), (0.55 * lay.width, a0 - 1.05, pz[1]), Material.BEAM, floor=k)
    )
    out.append(
        Box(
            (0.35 * lay.width, b1 + 1.05, pz[0]),
            (lay.width - 0.5, b1 + 1.2, pz[1]),
            Material.BEAM,
            floor=k,
        )
    )
    return out


def static_geometry(layout: CarparkLayout, k: int) -> list[Box]:
    """The boxes of floor ``k``'s structure (pillars, core, beams, lamps, outer walls).

    Floor and ceiling slabs and the ramps are planes, drawn by the renderer from the layout.
    """
    z0, ch, lay = layout.floor_z(k), layout.ceiling, layout
    boxes: list[Box] = []
    p = lay.pillar_size / 2
    (a0, a1), (b0, b1) = lay.aisles
    # Pillars.
    for x in lay.pillar_x:
        for y in lay.pillar_y:
            boxes.append(Box((x - p, y - p, z0), (x + p, y + p, z0 + ch), Material.PILLAR, floor=k))
    # Stair core between the middle bay rows and the ramp (through the slab above, so that
    # it closes the slab's edge along the ramp zone).
    cx0, cx1 = lay.core_x
    boxes.append(Box((cx0, a1, z0), (cx1, b0, z0 + lay.floor_height), Material.CORE, floor=k))
    # The slab's edges along the ramp-zone hole (slabs are planes; these close the gaps).
    rx0, ry0, rx1, ry1 = lay.ramp_zone
    if k > 0:
        for ya, yb in ((ry0 - lay.slab, ry0), (ry1, ry1 + lay.slab)):
            boxes.append(Box((rx0, ya, z0 - lay.slab), (rx1, yb, z0), Material.FLOOR, floor=k))
    # Beams: transverse (along y) over every pillar column, split at the pillar rows so that
    # each box stays short (tighter screen bounds), and one longitudinal beam over the middle.
    bz0, bw = z0 + ch - lay.beam_depth, 0.2
    ys = [0.0, *lay.pillar_y, lay.depth]
    for x in lay.pillar_x:
        for ya, yb in itertools.pairwise(ys):
            boxes.append(Box((x - bw, ya, bz0), (x + bw, yb, z0 + ch), Material.BEAM, floor=k))
    xs = [0.0, *lay.pillar_x, cx0]
    ymid = lay.pillar_y[1]
    for xa, xb in itertools.pairwise(xs):
        boxes.append(Box((xa, ymid - bw, bz0), (xb, ymid + bw, z0 + ch), Material.BEAM, floor=k))
    # Ceiling lights: tubes along the aisle centre lines and down the cross aisle.
    n = int(lay.width // lay.light_spacing)
    lz0, lz1 = z0 + ch - 0.1, z0 + ch - 0.03
    for y in lay.aisle_y:
        for i in range(n):
            x = (i + 0.5) * lay.width / n
            boxes.append(
                Box((x - 0.6, y - 0.07, lz0), (x + 0.6, y + 0.07, lz1), Material.LIGHT, floor=k)
            )
    x = lay.cross_aisle / 2
    for y in (a1 + 2.5, 0.5 * (a1 + b0), b0 - 2.5):
        boxes.append(
            Box((x - 0.07, y - 0.6, lz0), (x + 0.07, y + 0.6, lz1), Material.LIGHT, floor=k)
        )
    boxes += landmarks(lay, k)
    # Outer walls: openings on three sides, a solid west wall.
    t = lay.wall
    wx = [0.0, *lay.pillar_x, cx0, lay.width]
    op = lay.wall_openings
    boxes += _wall_x(lay, -t, 0.0, wx, k, op)
    boxes += _wall_x(lay, lay.depth, lay.depth + t, wx, k, op)
    wy = [0.0, a0, a1, 0.5 * (a1 + b0), b0, b1, lay.depth]
    boxes += _wall_y(lay, -t, 0.0, wy, k, False)
    boxes += _wall_y(lay, lay.width, lay.width + t, wy, k, op)
    return boxes
