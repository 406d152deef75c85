"""Vectorised ray casting of a :class:`~blindkit.sim.carpark.scene.Scene` in torch.

Per batch of ``F`` views (rays as ``(F, R)`` tensors per component, R pixels in tile order):

1. *Culling.* Only the view's storey is drawn, plus the boxes of the storeys above and below
   that lie near the ramp zone (the only place they can be seen from). Each box's projection,
   clipped at the near plane, gives a screen rectangle; the image is cut into
   ``tile x tile`` pixel tiles and only (tile, box) pairs whose rectangles overlap are
   intersected.
2. *Intersection.* Ray-box by the slab method over all pairs at once; the nearest hit per ray
   and its box come from one ``scatter_reduce(amin)`` on a packed ``(t, box)`` key. Floors
   and ceilings are ray-plane tests with the ramp-zone hole; ramps are sloped rectangles.
3. *Shading* (:mod:`.shading`): procedural textures per material, Lambert from the nearest
   ceiling lamps, ambient and daylight, emissive lamps and sky, fog, tone mapping, noise.

No per-pixel Python; the same code runs on CPU and GPU and is deterministic for a seed.
Depth is z-depth along the optical axis (metres). Selections are arithmetic blends, because
``torch.where`` and ``argmin`` over a middle dimension are several times slower on CPU.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from blindkit.sim.carpark.camera import CameraBatch
from blindkit.sim.carpark.layout import Material
from blindkit.sim.carpark.scene import Scene
from blindkit.sim.carpark.shading import Hits, shade
from blindkit.sim.carpark.textures import NoiseTable

__all__ = ["CarparkRenderer", "RenderOutput"]

_NEAR = 0.05
_BIG = 1e6  # "no hit" depth (finite, so that blends never make NaN)
_SCALE = float(2**20)  # depth quantum of the packed key: ~1 micrometre
_IDS = 4096.0  # box slots in the packed key (boxes drawn per batch must stay below)
# Plane codes: 4 * storey + kind.
_FLOOR, _CEIL, _RAMP, _GROUND = 0, 1, 2, 3


@dataclass
class RenderOutput:
    """What the renderer returns for ``F`` views of ``H x W`` pixels.

    Attributes:
        rgb: ``(F, 3, H, W)`` float in ``[0, 1]``.
        instance: ``(F, H, W)`` int64 car instance ids (0: not a car).
        class_mask: ``(F, 1, H, W)`` float, 1 on car pixels.
        depth: ``(F, H, W)`` z-depth in metres (``inf`` where a ray escapes to the sky).
    """

    rgb: Tensor
    instance: Tensor
    class_mask: Tensor
    depth: Tensor


class CarparkRenderer:
    """Render views of a scene.

    Args:
        scene: what to draw (moved to ``device``).
        tile: tile side in pixels for the screen-space culling.
        lamps: ceiling lamps that light each view (the nearest ones that are on).
        noise_std: standard deviation of the sensor noise added to the RGB.
        fog: fog density per metre; ``None`` keeps the scene's.
        device: where to render.

    Example:
        >>> from blindkit.sim.carpark import CarparkLayout, run_scene, DEFAULT_RIG, camera_batch
        >>> scene = run_scene(CarparkLayout(floors=2), "D1T1")
        >>> rot = torch.eye(3)[None]; pos = torch.tensor([[20.0, 8.0, 1.45]])
        >>> cams = camera_batch(DEFAULT_RIG[2], rot, pos, torch.zeros(1), 32)
        >>> CarparkRenderer(scene).render(cams).rgb.shape
        torch.Size([1, 3, 32, 32])
    """

    def __init__(
        self,
        scene: Scene,
        tile: int = 8,
        lamps: int = 5,
        noise_std: float = 0.01,
        fog: float | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        if tile < 1:
            raise ValueError(f"tile must be >= 1, got {tile}")
        self.device = torch.device(device)
        self.scene = scene.to(self.device)
        self.tile, self.lamps, self.noise_std = tile, lamps, noise_std
        self.fog = scene.lighting.fog_density if fog is None else fog
        self.noise = NoiseTable().to(self.device)
        sc = self.scene
        # One row per box: lo (3), hi (3), colour (3), material, storey, instance; a single
        # gather of this table replaces a dozen per-pixel gathers.
        self._attr = torch.cat(
            [
                sc.box_lo,
                sc.box_hi,
                sc.box_col,
                sc.box_mat[:, None].float(),
                sc.box_floor[:, None].float(),
                sc.box_inst[:, None].float(),
            ],
            1,
        )
        self._grids: dict[tuple[int, int], tuple[Tensor, Tensor, int, int]] = {}

    def _tile_grid(self, width: int, height: int) -> tuple[Tensor, Tensor, int, int]:
        """Pixel centres ``(T, S)`` u and v in tile-major order, and the tile counts."""
        key = (width, height)
        if key not in self._grids:
            ts = self.tile
            ty, tx = -(-height // ts), -(-width // ts)
            ly, lx = torch.meshgrid(torch.arange(ts), torch.arange(ts), indexing="ij")
            gy, gx = torch.meshgrid(torch.arange(ty), torch.arange(tx), indexing="ij")
            u = (gx.reshape(-1, 1) * ts + lx.reshape(1, -1)).float() + 0.5
            v = (gy.reshape(-1, 1) * ts + ly.reshape(1, -1)).float() + 0.5
            self._grids[key] = (u.to(self.device), v.to(self.device), ty, tx)
        return self._grids[key]

    # ------------------------------------------------------------------ boxes
    def _candidates(self, level: Tensor, cars: bool) -> tuple[Tensor, Tensor]:
        """Indices of the boxes any view may see, and the ``(F, B)`` per-view mask."""
        s = self.scene
        bf, lv = s.box_floor[None], level[:, None]
        valid = (bf == lv) | (((bf - lv).abs() == 1) & s.box_near[None])
        if not cars:
            valid &= s.box_inst[None] == 0
        idx = valid.any(0).nonzero().squeeze(1)
        if len(idx) >= _IDS:
            raise ValueError(f"{len(idx)} boxes in one batch; render fewer floors per batch")
        return idx, valid[:, idx]

    def _screen_rects(self, lo: Tensor, hi: Tensor, cams: CameraBatch) -> tuple[Tensor, Tensor]:
        """Screen rectangles of boxes clipped at the near plane.

        Returns:
            ``(F, B, 4)`` rectangles ``u0, v0, u1, v1`` and ``(F, B)`` whether any part of
            the box lies in front of the camera.
        """
        bits = torch.arange(8, device=lo.device)
        sel = torch.stack([(bits & 1) > 0, (bits & 2) > 0, (bits & 4) > 0], -1).float()
        corners = lo[:, None] + sel[None] * (hi - lo)[:, None]  # (B, 8, 3)
        rel = corners[None] - cams.position[:, None, None]  # (F, B, 8, 3)
        f, b = rel.shape[:2]
        pc = torch.bmm(rel.reshape(f, b * 8, 3), cams.rotation).reshape(f, b, 8, 3)
        e0, e1 = _EDGES[:, 0].to(lo.device), _EDGES[:, 1].to(lo.device)
        pa, pb = pc[:, :, e0], pc[:, :, e1]
        za, zb = pa[..., 2], pb[..., 2]
        cross = (za > _NEAR) != (zb > _NEAR)
        s = ((za - _NEAR) / (za - zb + (~cross).float())).clamp(0, 1)
        pe = pa + s.unsqueeze(-1) * (pb - pa)
        pts = torch.cat([pc, pe], 2)
        ok = torch.cat([pc[..., 2] > _NEAR, cross], 2).float()
        zz = pts[..., 2].clamp_min(_NEAR)
        k = cams.intrinsics
        u = k[:, 0, None, None] * pts[..., 0] / zz + k[:, 2, None, None]
        v = k[:, 1, None, None] * pts[..., 1] / zz + k[:, 3, None, None]
        pen = (1.0 - ok) * 1e9
        rect = torch.stack(
            [(u + pen).amin(-1), (v + pen).amin(-1), (u - pen).amax(-1), (v - pen).amax(-1)], -1
        )
        return rect, ok.amax(-1) > 0

    def _pairs(
        self, rect: Tensor, vis: Tensor, tiles: tuple[int, int]
    ) -> tuple[Tensor, Tensor, Tensor]:
        """(view, box, tile) triples whose tile overlaps the box's rectangle."""
        ty, tx = tiles
        ts = self.tile
        lo = torch.floor(rect[..., :2] / ts)
        hi = torch.floor(rect[..., 2:] / ts)
        x0, y0 = lo[..., 0].clamp(0, tx - 1), lo[..., 1].clamp(0, ty - 1)
        x1, y1 = hi[..., 0].clamp(-1, tx - 1), hi[..., 1].clamp(-1, ty - 1)
        vis = vis & (x1 >= x0) & (y1 >= y0) & (hi[..., 0] >= 0) & (hi[..., 1] >= 0)
        vis &= (lo[..., 0] < tx) & (lo[..., 1] < ty)
        f, b = vis.nonzero(as_tuple=True)
        x0, y0 = x0[f, b].long(), y0[f, b].long()
        nx = x1[f, b].long() - x0 + 1
        count = nx * (y1[f, b].long() - y0 + 1)
        rep = torch.repeat_interleave(torch.arange(len(f), device=rect.device), count)
        start = (torch.cumsum(count, 0) - count)[rep]
        off = torch.arange(len(rep), device=rect.device) - start
        tile = (y0[rep] + off // nx[rep]) * tx + x0[rep] + off % nx[rep]
        return f[rep], b[rep], tile

    def _boxes(
        self,
        cams: CameraBatch,
        inv: tuple[Tensor, Tensor, Tensor],
        tiles: tuple[int, int],
        cars: bool,
    ) -> tuple[Tensor, Tensor]:
        """Nearest box hit per ray: ``(F * T, S)`` depth (``_BIG``: none) and box index."""
        nf = len(cams)
        nt, ns = tiles[0] * tiles[1], self.tile * self.tile
        key = torch.full(
            (nf * nt, ns), _BIG * _SCALE * _IDS, dtype=torch.float64, device=self.device
        )
        idx, valid = self._candidates(cams.level, cars)
        if len(idx):
            lo, hi = self.scene.box_lo[idx], self.scene.box_hi[idx]
            rect, vis = self._screen_rects(lo, hi, cams)
            f, b, tile = self._pairs(rect, vis & valid, tiles)
            if len(f):
                g = f * nt + tile
                o = cams.position[f]
                t_near = torch.full((len(f), ns), -_BIG, device=self.device)
                t_far = torch.full((len(f), ns), _BIG, device=self.device)
                for axis in range(3):
                    i = inv[axis].reshape(nf * nt, ns)[g]
                    t1 = (lo[b, axis] - o[:, axis])[:, None] * i
                    t2 = (hi[b, axis] - o[:, axis])[:, None] * i
                    t_near = torch.maximum(t_near, torch.minimum(t1, t2))
                    t_far = torch.minimum(t_far, torch.maximum(t1, t2))
                miss = (t_near > t_far) | (t_near < _NEAR)
                t_val = (t_near + miss * (2 * _BIG)).clamp(max=_BIG)
                packed = torch.floor(t_val.double() * _SCALE) * _IDS + b[:, None].double()
                key.scatter_reduce_(0, g[:, None].expand(-1, ns), packed, "amin")
        slot = torch.remainder(key, _IDS)
        depth = ((key - slot) / (_IDS * _SCALE)).float()
        box = idx[slot.long().clamp(max=max(len(idx) - 1, 0))] if len(idx) else slot.long()
        return depth, box

    # ------------------------------------------------------------------ planes
    def _zone_visible(self, cams: CameraBatch) -> bool:
        """Whether any view sees the ramp zone (the only window onto other storeys)."""
        lay = self.scene.layout
        x0, y0, x1, y1 = lay.ramp_zone
        lo = torch.tensor([[x0, y0, -1.0]], device=self.device)
        hi = torch.tensor([[x1, y1, lay.floors * lay.floor_height + 1.0]], device=self.device)
        rect, vis = self._screen_rects(lo, hi, cams)
        vis &= (rect[..., 2] >= 0) & (rect[..., 0] <= cams.width)
        vis &= (rect[..., 3] >= 0) & (rect[..., 1] <= cams.height)
        return bool(vis.any())

    def _planes(self, cams: CameraBatch, d: tuple[Tensor, Tensor, Tensor]) -> tuple[Tensor, Tensor]:
        """Nearest slab, ramp or ground hit per ray: ``(F, R)`` depth and plane code.

        The ramps and the other storeys' slabs lie in or beyond the ramp zone, so they are
        only tested when some view of the batch sees the zone.
        """
        lay = self.scene.layout
        dx, dy, dz = d
        ox, oy, oz = (cams.position[:, i, None] for i in range(3))
        lv = cams.level[:, None].float()
        iz = 1.0 / (dz + (dz.abs() < 1e-9).float() * 1e-9)
        best = torch.full_like(dx, _BIG)
        code = torch.zeros_like(dx)
        fx0, fy0, fx1, fy1 = lay.footprint
        hx0, hy0, hx1, hy1 = lay.ramp_zone
        top = lay.floors - 1

        def keep(t: Tensor, ok: Tensor, c: Tensor | float) -> None:
            nonlocal best, code
            t = t + (~ok) * (2 * _BIG)
            better = (t < best).float()
            best = torch.minimum(best, t)
            code = code + better * (c - code)

        zone = self._zone_visible(cams)
        for rel in (-1, 0, 1) if zone else (0,):
            k = lv + rel
            exists = (k >= 0) & (k <= top)
            for kind, dz_off in ((_FLOOR, 0.0), (_CEIL, lay.ceiling)):
                t = (k * lay.floor_height + dz_off - oz) * iz
                px, py = ox + t * dx, oy + t * dy
                inside = (px >= fx0) & (px <= fx1) & (py >= fy0) & (py <= fy1)
                holed = (k > 0) if kind == _FLOOR else (k < top)
                hole = (px > hx0) & (px < hx1) & (py > hy0) & (py < hy1) & holed
                keep(t, inside & ~hole & (t > _NEAR) & exists, 4 * k + kind)
            if not zone:
                continue
            # Ramp k rises from (y0, z_k) to (y1, z_k+1) across the ramp zone.
            ly, h = hy1 - hy0, lay.floor_height
            den = dz * ly - dy * h
            den = den + (den.abs() < 1e-9).float() * 1e-9
            t = ((k * h - oz) * ly - (hy0 - oy) * h) / den
            px, py = ox + t * dx, oy + t * dy
            on = (px >= hx0) & (px <= hx1) & (py >= hy0) & (py <= hy1)
            keep(t, on & (t > _NEAR) & (k >= 0) & (k < top), 4 * k + _RAMP)
        t = (-0.02 - oz) * iz
        px, py = ox + t * dx, oy + t * dy
        outside = (px < fx0) | (px > fx1) | (py < fy0) | (py > fy1)
        keep(t, outside & (t > _NEAR), float(_GROUND))
        return best, code

    # ------------------------------------------------------------------ render
    @torch.no_grad()
    def render(self, cams: CameraBatch, cars: bool = True, seed: int = 0) -> RenderOutput:
        """Render every view of ``cams``.

        Args:
            cams: the views.
            cars: draw the parked cars (``False``: the same views without cars).
            seed: seed of the sensor noise.
        """
        dev = self.device
        rot, pos = cams.rotation.to(dev, torch.float32), cams.position.to(dev, torch.float32)
        k = cams.intrinsics.to(dev, torch.float32)
        cams = CameraBatch(rot, pos, k, cams.level.to(dev), cams.width, cams.height)
        u, v, ty, tx = self._tile_grid(cams.width, cams.height)
        nf = len(cams)
        cu = (u.reshape(1, -1) - k[:, 2:3]) / k[:, 0:1]  # (F, R)
        cv = (v.reshape(1, -1) - k[:, 3:4]) / k[:, 1:2]
        # World ray directions with camera z = 1, so the ray parameter is the z-depth.
        dx, dy, dz = (rot[:, i, 0:1] * cu + rot[:, i, 1:2] * cv + rot[:, i, 2:3] for i in range(3))
        d = (dx, dy, dz)
        inv = (_reciprocal(dx), _reciprocal(dy), _reciprocal(dz))
        t_box, b_box = self._boxes(cams, inv, (ty, tx), cars)
        t_box, b_box = t_box.reshape(nf, -1), b_box.reshape(nf, -1)
        t_pl, code = self._planes(cams, d)
        box_wins = (t_box <= t_pl) & (t_box < _BIG * 0.5)
        t = torch.minimum(t_box, t_pl)
        sky = t >= _BIG * 0.5
        bw = box_wins.float()
        code_l = code.long()
        kind, storey = code_l % 4, code_l // 4
        plane_mat = torch.tensor(
            [int(Material.FLOOR), int(Material.CEILING), int(Material.RAMP), int(Material.GROUND)],
            device=dev,
        )[kind]
        attr = self._attr[b_box.reshape(-1)].T.reshape(12, nf, -1)  # one gather per pixel
        mat = plane_mat + box_wins.long() * (attr[9].long() - plane_mat)
        mat = mat * (~sky)  # Material.SKY == 0
        flo = storey + box_wins.long() * (attr[10].long() - storey)
        flo = flo - (kind == _GROUND).long() * (~box_wins) * (flo + 1)
        inst = attr[11].long() * box_wins
        t0 = t * (~sky)
        p = (pos[:, 0, None] + t0 * dx, pos[:, 1, None] + t0 * dy, pos[:, 2, None] + t0 * dz)
        normal = self._normals(d, inv, attr, bw, kind, cams)
        col = (attr[6:9] * bw + (1.0 - bw)).permute(1, 2, 0)
        hits = Hits(p, normal, mat, col, flo)
        rgb = shade(
            self.scene,
            self.noise,
            cams,
            hits,
            d,
            t,
            sky,
            seed,
            self.lamps,
            self.fog,
            self.noise_std,
        )
        return self._to_images(rgb, inst, torch.where(sky, float("inf"), t), (nf, ty, tx), cams)

    def _normals(
        self,
        d: tuple[Tensor, Tensor, Tensor],
        inv: tuple[Tensor, Tensor, Tensor],
        attr: Tensor,
        bw: Tensor,
        kind: Tensor,
        cams: CameraBatch,
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Unit normals facing the ray (per component, ``(F, R)`` each).

        A box's face is the axis whose slab the ray entered last.
        """
        lay = self.scene.layout
        enter = []
        for axis in range(3):
            o = cams.position[:, axis, None]
            t1 = (attr[axis] - o) * inv[axis]
            t2 = (attr[3 + axis] - o) * inv[axis]
            enter.append(torch.minimum(t1, t2))
        ex = ((enter[0] >= enter[1]) & (enter[0] >= enter[2])).float()
        ey = (1 - ex) * (enter[1] >= enter[2]).float()
        ez = (1 - ex) * (1 - ey)
        face = [ex, ey, ez]
        sign = [1.0 - 2.0 * (c > 0).float() for c in d]  # against the ray
        rise = lay.floor_height / (lay.ramp_zone[3] - lay.ramp_zone[1])
        norm = (1 + rise * rise) ** 0.5
        ramp = (kind == _RAMP).float()
        # Slabs and ground: +-z; ramps: (0, -rise, 1) / norm facing the ray.
        ramp_sign = 1.0 - 2.0 * ((-rise * d[1] + d[2]) > 0).float()
        pl_y = ramp * ramp_sign * (-rise / norm)
        pl_z = ramp * ramp_sign / norm + (1 - ramp) * sign[2]
        return (
            bw * face[0] * sign[0],
            bw * face[1] * sign[1] + (1 - bw) * pl_y,
            bw * face[2] * sign[2] + (1 - bw) * pl_z,
        )

    def _to_images(
        self,
        rgb: Tensor,
        inst: Tensor,
        depth: Tensor,
        tiles: tuple[int, int, int],
        cams: CameraBatch,
    ) -> RenderOutput:
        nf, ty, tx = tiles
        ts, h, w = self.tile, cams.height, cams.width

        def img(x: Tensor) -> Tensor:
            c = x.shape[-1] if x.ndim == 3 else 1
            x = x.reshape(nf, ty, tx, ts, ts, c).permute(0, 5, 1, 3, 2, 4)
            return x.reshape(nf, c, ty * ts, tx * ts)[:, :, :h, :w]

        inst_img = img(inst)[:, 0].contiguous()
        return RenderOutput(
            rgb=img(rgb).contiguous(),
            instance=inst_img,
            class_mask=(inst_img > 0).float()[:, None],
            depth=img(depth)[:, 0].contiguous(),
        )


def _reciprocal(c: Tensor) -> Tensor:
    """``1 / c`` with exact zeros nudged to 1e-9 (a ray parallel to a slab)."""
    return 1.0 / (c + (c.abs() < 1e-9).float() * 1e-9)


# The 12 edges of a box as corner pairs (corner bits: x=1, y=2, z=4).
_EDGES = torch.tensor(
    [[a, a | bit] for bit in (1, 2, 4) for a in range(8) if not a & bit], dtype=torch.long
)
