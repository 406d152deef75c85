"""Shading of ray hits: per-material procedural albedo, lamps, daylight, sky, fog, tone curve.

Pixels are sorted by material so each texture runs on its own contiguous slice. Light is
Lambert from the ``lamps`` nearest ceiling lamps that are on (distance falloff, no shadows:
a view rendered without cars differs only inside the car mask), a hemispherical ambient,
daylight that decays inwards from the wall openings, emissive lamps and sky; then optional
distance fog, a filmic tone curve and seeded sensor noise. Selections are arithmetic blends
(``torch.where`` is slow on CPU).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from blindkit.sim.carpark.camera import CameraBatch
from blindkit.sim.carpark.layout import Material
from blindkit.sim.carpark.scene import Scene
from blindkit.sim.carpark.textures import NoiseTable, Surface, material_albedo

__all__ = ["Hits", "albedo", "shade"]


class Hits(NamedTuple):
    """What each ray hit, per view ``F`` and pixel ``R``: the inputs of the shading.

    Attributes:
        p: hit points, per component ``(F, R)``.
        n: unit normals facing the rays, per component.
        mat: materials ``(F, R)`` (:class:`Material`; 0 where the ray escaped).
        col: per-primitive colours ``(F, R, 3)``.
        flo: storeys of the primitives ``(F, R)``.
    """

    p: tuple[Tensor, Tensor, Tensor]
    n: tuple[Tensor, Tensor, Tensor]
    mat: Tensor
    col: Tensor
    flo: Tensor


def albedo(scene: Scene, noise: NoiseTable, hits: Hits) -> Tensor:
    """``(F, R, 3)`` albedo, each material textured on its own sorted slice of pixels."""
    p, n, mat, col, flo = hits
    shape = mat.shape
    m = mat.reshape(-1)
    order = torch.argsort(m)
    counts = torch.bincount(m, minlength=len(Material)).tolist()
    packed = torch.stack([*p, *n, *col.unbind(-1), flo.to(p[0].dtype)], -1).reshape(-1, 10)
    rows = packed[order].T.contiguous()
    out = torch.empty(len(m), 3, device=p[0].device)
    start = 0
    for mid, cnt in enumerate(counts):
        if cnt == 0:
            continue
        r = rows[:, start : start + cnt]
        surf = Surface(r[0], r[1], r[2], r[3], r[4], r[5], r[6:9].T, r[9].long())
        out[start : start + cnt] = material_albedo(
            Material(mid), surf, scene.layout, noise, scene.cue_col
        )
        start += cnt
    res = torch.empty_like(out)
    res[order] = out
    return res.view(*shape, 3)


def shade(
    scene: Scene,
    noise: NoiseTable,
    cams: CameraBatch,
    hits: Hits,
    d: tuple[Tensor, Tensor, Tensor],
    t: Tensor,
    sky: Tensor,
    seed: int,
    lamps: int = 5,
    fog: float = 0.0,
    noise_std: float = 0.01,
) -> Tensor:
    """``(F, R, 3)`` RGB of the ray hits, tone-mapped.

    Args:
        scene: the scene (lamps, lighting, layout).
        noise: the texture noise table.
        cams: the views.
        hits: what each ray hit (:class:`Hits`).
        d: ray directions.
        t: depths (``>= 1e5`` where a ray escaped).
        sky: rays that escaped.
        seed: sensor-noise seed.
        lamps: nearest lamps that light each view.
        fog: fog density per metre.
        noise_std: sensor noise.
    """
    s, light, lay = scene, scene.lighting, scene.layout
    base = albedo(scene, noise, hits)
    p, n, mat, col = hits.p, hits.n, hits.mat, hits.col
    dev = p[0].device
    irr = light.ambient * (0.8 + 0.2 * n[2].abs())
    lamp_rgb = torch.tensor(light.lamp_colour, device=dev)
    lam = torch.zeros_like(irr)
    if len(s.lamp_pos) and lamps > 0:
        ok = s.lamp_on[None] & (s.lamp_floor[None] == cams.level[:, None])
        dist = (s.lamp_pos[None] - cams.position[:, None]).norm(dim=-1) + (~ok) * 1e9
        dk, ik = dist.topk(min(lamps, dist.shape[1]), dim=1, largest=False)
        for j in range(ik.shape[1]):
            lp = s.lamp_pos[ik[:, j]]
            on = (dk[:, j, None] < 1e8).float()
            vx, vy, vz = (lp[:, i, None] - p[i] for i in range(3))
            d2 = (vx * vx + vy * vy + vz * vz).clamp_min(0.05)
            cos = ((vx * n[0] + vy * n[1] + vz * n[2]) * torch.rsqrt(d2)).clamp_min(0.0)
            lam = lam + on * cos * (9.0 / (d2 + 9.0))
    x, y = p[0], p[1]
    edge = torch.minimum(torch.minimum(y, lay.depth - y), lay.width - x).clamp_min(0)
    day = light.daylight * torch.exp(-edge / 5.0) * float(lay.wall_openings)
    sky_rgb = torch.tensor(light.sky_colour, device=dev)
    irr3 = (
        irr[..., None]
        + (light.lamp_intensity * lam)[..., None] * lamp_rgb
        + day[..., None] * sky_rgb
    )
    rgb = base * irr3
    emit = (mat == Material.LIGHT).float()[..., None]
    rgb = rgb + emit * (col * 2.5 * lamp_rgb - rgb)
    up = d[2] * torch.rsqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    skyf = sky.float()[..., None]
    rgb = rgb + skyf * (sky_rgb * (1.1 + 0.4 * up[..., None]).clamp(0.6, 1.6) - rgb)
    if fog > 0:
        metric = (t * (~sky) + 1e3 * sky) * torch.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        keep = torch.exp(-fog * metric)[..., None]
        rgb = rgb * keep + torch.tensor(light.fog_colour, device=dev) * (1 - keep)
    rgb = (1.0 - torch.exp(-light.exposure * rgb)).clamp_min(0) ** (1 / 2.2)
    if noise_std > 0:
        g = torch.Generator(device=dev).manual_seed(int(seed))
        rgb = rgb + noise_std * torch.randn(rgb.shape, generator=g, device=dev)
    return rgb.clamp(0.0, 1.0)
