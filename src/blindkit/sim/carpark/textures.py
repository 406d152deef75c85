"""Procedural surface textures: concrete noise, painted bay lines and arrows, hazard stripes.

Textures are functions of the world hit point, so they are the same from every viewpoint
and on every floor (the paper's floors are structurally identical). Noise comes from one
tileable multi-octave table sampled with ``grid_sample`` (one lookup per pixel), far cheaper
than hashing lattice points per pixel. The renderer calls :func:`material_albedo` once per
material on the contiguous run of pixels of that material, so each texture only touches its
own pixels; selections are arithmetic blends (``torch.where`` is slow on CPU).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from blindkit.sim.carpark.layout import ZONE_COLOURS, CarparkLayout, Material

__all__ = ["BASE_ALBEDO", "NoiseTable", "Surface", "material_albedo"]

#: Base linear albedo of the structural materials.
BASE_ALBEDO: dict[Material, tuple[float, float, float]] = {
    Material.FLOOR: (0.42, 0.42, 0.43),
    Material.CEILING: (0.50, 0.50, 0.49),
    Material.WALL: (0.55, 0.54, 0.51),
    Material.PILLAR: (0.60, 0.59, 0.56),
    Material.BEAM: (0.50, 0.50, 0.49),
    Material.RAMP: (0.46, 0.45, 0.44),
    Material.CORE: (0.70, 0.69, 0.62),
    Material.GROUND: (0.30, 0.32, 0.27),
}
_WHITE_PAINT = (0.86, 0.86, 0.82)
_YELLOW = (0.80, 0.62, 0.05)
_BLACK = (0.05, 0.05, 0.05)


class NoiseTable:
    """A tileable 2-channel value-noise table (channel 0 fine, channel 1 blotchy), unit std.

    Args:
        size: table side in texels.
        period: metres covered by one tile.
        seed: the building's seed (textures do not change between days).
    """

    def __init__(self, size: int = 256, period: float = 40.0, seed: int = 7) -> None:
        g = torch.Generator().manual_seed(seed)
        chans = []
        for octaves in ((8, 16, 32, 64, 128), (4, 8, 16)):
            acc = torch.zeros(size, size)
            for res in octaves:
                grid = torch.rand(1, 1, res, res, generator=g).repeat(1, 1, 3, 3)
                up = F.interpolate(
                    grid, size=(3 * size, 3 * size), mode="bicubic", align_corners=False
                )
                acc += (res / octaves[0]) ** -0.8 * up[0, 0, size : 2 * size, size : 2 * size]
            chans.append((acc - acc.mean()) / acc.std().clamp_min(1e-6))
        self.table = F.pad(torch.stack(chans)[None], (1, 1, 1, 1), mode="circular")
        self.size, self.period = size, period

    def to(self, device: torch.device | str) -> NoiseTable:
        """Move the table to ``device`` (in place); returns ``self``."""
        self.table = self.table.to(device)
        return self

    def sample(self, a: Tensor, b: Tensor) -> tuple[Tensor, Tensor]:
        """Fine and blotchy noise at plane coordinates ``(a, b)`` (metres), each like ``a``."""
        n = self.size + 1
        u = torch.remainder(a / self.period, 1.0) * (self.size / n * 2) + (2 / n - 1)
        v = torch.remainder(b / self.period, 1.0) * (self.size / n * 2) + (2 / n - 1)
        grid = torch.stack([u, v], -1).reshape(1, 1, -1, 2).to(self.table.dtype)
        out = F.grid_sample(self.table, grid, mode="bilinear", align_corners=True)[0, :, 0]
        return out[0].view_as(a), out[1].view_as(a)


@dataclass
class Surface:
    """Points of one material: coordinates, unit normal components, colour, storey."""

    x: Tensor
    y: Tensor
    z: Tensor
    nx: Tensor
    ny: Tensor
    nz: Tensor
    colour: Tensor
    floor: Tensor


def _stripes(x: Tensor, period: float, duty: float) -> Tensor:
    return (torch.remainder(x / period, 1.0) < duty).float()


def _rgb(like: Tensor, rgb: tuple[float, float, float]) -> Tensor:
    return like.new_tensor(rgb)


def _blend(base: Tensor, paint: Tensor, w: Tensor) -> Tensor:
    """``base`` (M, 3) towards ``paint`` ((3,) or (M, 3)) by weight ``w`` (M,)."""
    return base + w.unsqueeze(-1) * (paint - base)


def _floor_marks(layout: CarparkLayout, x: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
    """Floor paint coverage ``(white, tyre_wear)`` in ``[0, 1]``."""
    in_bays = (x > layout.bay_x0 - 0.05) & (x < layout.bay_x1 + 0.05)
    on_line = torch.remainder(x - layout.bay_x0 + 0.05, layout.bay_width) < 0.1
    row = torch.zeros_like(in_bays)
    for y0, y1, _ in layout.bay_rows:
        row |= (y > y0 + 0.25) & (y < y1 - 0.05)
    white = in_bays & on_line & row
    wear = torch.zeros_like(x)
    for yc, sgn in zip(layout.aisle_y, (1.0, -1.0), strict=True):
        ady = (y - yc).abs()
        wear = wear + torch.exp(-(((ady - 0.8) / 0.3) ** 2)) * (ady < layout.aisle_width / 2)
        for xa in (layout.bay_x0 + 8.0, layout.bay_x0 + 22.0, layout.bay_x0 + 36.0):
            ax = (x - xa) * sgn
            white |= (ax > -1.3) & (ax < 0.2) & (ady < 0.12)
            white |= (ax >= 0.2) & (ax < 1.1) & (ady < 0.5 * (1.0 - (ax - 0.2) / 0.9))
    # Pedestrian crossings: zebra stripes across aisle 1 and aisle 2 at different places.
    for (ya, yb), xz in zip(
        layout.aisles, (layout.bay_x0 + 29.0, layout.bay_x0 + 17.0), strict=True
    ):
        across = (y > ya + 0.3) & (y < yb - 0.3) & ((x - xz).abs() < 1.2)
        white |= across & (torch.remainder(y - ya, 0.8) < 0.4)
    xc, yc = layout.cross_aisle / 2, 0.5 * (layout.aisles[0][1] + layout.aisles[1][0])
    ay, adx = yc - y, (x - xc).abs()
    white |= (ay > -1.3) & (ay < 0.2) & (adx < 0.12)
    white |= (ay >= 0.2) & (ay < 1.1) & (adx < 0.5 * (1.0 - (ay - 0.2) / 0.9))
    return white.float(), wear.clamp(max=1.0)


def material_albedo(
    material: Material,
    s: Surface,
    layout: CarparkLayout,
    noise: NoiseTable,
    cue_col: Tensor | None,
) -> Tensor:
    """Albedo ``(M, 3)`` of ``M`` points of one ``material``.

    Args:
        material: the material of every point.
        s: the points.
        layout: the structure (painted markings, door positions).
        noise: the noise table.
        cue_col: ``(floors, 3)`` floor paint, or ``None`` (no floor-specific cues).
    """
    if material in (Material.LIGHT, Material.TYRE, Material.SKY):
        return s.colour
    zl = s.z - s.floor.clamp_min(0).to(s.z.dtype) * layout.floor_height
    horiz = (s.nz.abs() > 0.5).float()
    xface = (s.nx.abs() > 0.5).float()
    a = s.x + xface * (s.y - s.x)  # along the face
    b = s.z + horiz * (s.y - s.z)
    fine, blotch = noise.sample(a, b)
    if material == Material.SIGN:
        return (s.colour * (1.0 + 0.03 * fine).unsqueeze(-1)).clamp(0, 1)
    if material in (Material.CAR_BODY, Material.CAR_GLASS):
        if material == Material.CAR_GLASS:
            return (
                s.colour + (0.10 * horiz + 0.04 * (1.0 + fine.clamp(-1, 1))).unsqueeze(-1)
            ).clamp(0, 1)
        paint = s.colour * (1.0 + 0.03 * fine).unsqueeze(-1)
        sill = (zl < 0.42).float() * (1.0 - horiz)
        return (paint * (1.0 - 0.45 * sill).unsqueeze(-1)).clamp(0, 1)
    base = _rgb(s.x, BASE_ALBEDO[material])
    out = base * (1.0 + 0.07 * fine + 0.06 * blotch).unsqueeze(-1)
    if cue_col is not None and material in (Material.PILLAR, Material.WALL, Material.CORE):
        # Floor-specific cues (off by default): a wide band in the floor's colour, the whole
        # pillar shaft between the hazard stripes and the zone band, a wall dado up to 1.3 m
        # (a narrower band, 0.25-0.5 m, was 1-2 px at 64 px: no model could read the storey).
        paint = cue_col.to(out)[s.floor.clamp(0, len(cue_col) - 1)]
        lo, hi = (0.3, 1.3) if material == Material.WALL else (0.95, 1.8)
        band = ((zl > lo) & (zl < hi)).float() * (1.0 - horiz)
        out = _blend(out, paint, band)
    if material == Material.FLOOR:
        white, wear = _floor_marks(layout, s.x, s.y)
        stain = (blotch - 1.7).clamp(0.0, 0.5) * 0.5
        out = out * (1.0 - 0.18 * wear - stain).unsqueeze(-1)
        out = _blend(out, _rgb(out, _WHITE_PAINT), 0.92 * white)
    elif material == Material.RAMP:
        grooves = _stripes(s.y, 0.3, 0.3) * (s.nz > 0).float()  # the underside is plain
        out = out * (1.0 - 0.25 * grooves).unsqueeze(-1)
    elif material == Material.WALL:
        out = out * (1.0 - 0.2 * _stripes(zl, 0.6, 0.06)).unsqueeze(-1)
    elif material == Material.PILLAR:
        hazard = _stripes(a + zl, 0.35, 0.5)
        stripes = _blend(_rgb(out, _BLACK).expand_as(out), _rgb(out, _YELLOW), hazard)
        out = _blend(out, stripes, (zl < 0.9).float() * (1.0 - horiz))
        # Zone colour of the pillar's column, a band near the top.
        cols = torch.tensor(layout.pillar_x, device=s.x.device)
        column = (s.x[:, None] - cols[None]).abs().argmin(1)
        zone = torch.tensor(ZONE_COLOURS, device=s.x.device)[column % len(ZONE_COLOURS)]
        out = _blend(out, zone, ((zl > 1.85) & (zl < 2.2)).float() * (1.0 - horiz))
    elif material == Material.CORE:
        side = (1.0 - horiz) * (1.0 - xface)
        cx0 = layout.core_x[0]
        door = side * ((s.x > cx0 + 0.7) & (s.x < cx0 + 1.7) & (zl < 2.1)).float()
        sign = side * ((s.x > cx0 + 0.5) & (s.x < cx0 + 1.9) & (zl > 2.15) & (zl < 2.45)).float()
        out = _blend(out, _rgb(out, (0.08, 0.35, 0.18)), door)
        out = _blend(out, _rgb(out, (0.05, 0.45, 0.15)), sign)
    return out.clamp(0.0, 1.0)
