"""The driving route: every aisle of every floor, and the ramps between them.

On each floor the vehicle enters at the east end of aisle 2, drives it westwards, turns down
the cross aisle, drives aisle 1 eastwards and climbs the ramp to the next floor. Corners are
rounded; each run adds its own smooth lateral offset, heading wobble and pitch/roll noise,
and samples frames at its own phase and spacing, so two runs never see identical views.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from blindkit.downstream.pose import matrix_from_ypr
from blindkit.sim.carpark.layout import CarparkLayout

__all__ = ["Trajectory", "TrajectoryConfig", "drive", "route_polyline"]


@dataclass(frozen=True)
class TrajectoryConfig:
    """How a run drives.

    Args:
        spacing: mean distance between frames (m).
        rig_height: height of the camera rig over the road.
        turn_radius: radius of the rounded corners.
        lateral_sigma: standard deviation of the lateral offset from the lane centre (m).
        heading_sigma_deg: heading wobble.
        tilt_sigma_deg: pitch and roll noise.
        correlation: correlation length of the noises (m).
    """

    spacing: float = 0.5
    rig_height: float = 1.45
    turn_radius: float = 3.0
    lateral_sigma: float = 0.3
    heading_sigma_deg: float = 1.5
    tilt_sigma_deg: float = 0.6
    correlation: float = 6.0


@dataclass
class Trajectory:
    """Vehicle poses of a run (building frame).

    Attributes:
        position: ``(N, 3)`` rig positions.
        rotation: ``(N, 3, 3)`` vehicle (x forward, y left, z up) to building rotations.
        level: ``(N,)`` nearest storey (the floor label of a frame).
        distance: ``(N,)`` distance driven (m).
    """

    position: Tensor
    rotation: Tensor
    level: Tensor
    distance: Tensor

    def __len__(self) -> int:
        return int(self.position.shape[0])


def route_polyline(layout: CarparkLayout) -> Tensor:
    """``(V, 2)`` corner points of the whole route in plan (x, y), floor after floor."""
    ax = layout.width - layout.ramp_width / 2
    x_w = layout.cross_aisle / 2
    y1, y2 = layout.aisle_y
    pts: list[tuple[float, float]] = [(ax - 1.0, y2)]
    for k in range(layout.floors):
        if k:
            pts.append((ax, y2))
        pts += [(x_w, y2), (x_w, y1)]
        pts.append((ax, y1) if k < layout.floors - 1 else (layout.core_x[0] - 1.0, y1))
    return torch.tensor(pts, dtype=torch.float64)


def _rounded(points: Tensor, radius: float, step: float) -> Tensor:
    """Densify a polyline at ``step`` metres, rounding each corner with a circular arc."""
    out: list[Tensor] = []
    n = len(points)
    start = points[0]
    for i in range(1, n):
        a, b = points[i - 1], points[i]
        if i < n - 1:
            c = points[i + 1]
            d_in, d_out = F.normalize(b - a, dim=0), F.normalize(c - b, dim=0)
            turn = math.atan2(float(d_in[0] * d_out[1] - d_in[1] * d_out[0]), float(d_in @ d_out))
            cut = min(
                radius * math.tan(abs(turn) / 2),
                0.45 * float((b - a).norm()),
                0.45 * float((c - b).norm()),
            )
            p_in, p_out = b - d_in * cut, b + d_out * cut
        else:
            p_in = p_out = b
            turn, cut = 0.0, 0.0
        seg = int(max(1, math.ceil(float((p_in - start).norm()) / step)))
        s = torch.linspace(0, 1, seg + 1, dtype=points.dtype)[:-1, None]
        out.append(start + s * (p_in - start))
        if cut > 0:
            r = cut / math.tan(abs(turn) / 2)
            normal = torch.stack([-d_in[1], d_in[0]]) * math.copysign(1.0, turn)
            centre = p_in + normal * r
            a0 = math.atan2(float(p_in[1] - centre[1]), float(p_in[0] - centre[0]))
            m = int(max(2, math.ceil(abs(turn) * r / step)))
            ang = a0 + torch.linspace(0, turn, m + 1, dtype=points.dtype)[:-1]
            out.append(centre + r * torch.stack([torch.cos(ang), torch.sin(ang)], -1))
        start = p_out
    out.append(points[-1:])
    return torch.cat(out)


def _smooth_noise(n: int, step: float, corr: float, sigma: float, rng: random.Random) -> Tensor:
    """``n`` samples of Gaussian-smoothed white noise with standard deviation ``sigma``."""
    if sigma <= 0:
        return torch.zeros(n, dtype=torch.float64)
    g = torch.Generator().manual_seed(rng.getrandbits(62))
    width = max(1, int(corr / step))
    raw = torch.randn(n + 6 * width, generator=g, dtype=torch.float64)
    x = torch.arange(-3 * width, 3 * width + 1, dtype=torch.float64)
    kernel = torch.exp(-0.5 * (x / width) ** 2)
    sm = F.conv1d(raw[None, None], (kernel / kernel.norm())[None, None])[0, 0][:n]
    return sm * sigma


def drive(layout: CarparkLayout, config: TrajectoryConfig, seed: int) -> Trajectory:
    """Sample the frames of one run along the route.

    Args:
        layout: the car park.
        config: spacing and noise.
        seed: the run's seed (offsets, wobble, frame phase).
    """
    if config.spacing <= 0:
        raise ValueError(f"TrajectoryConfig.spacing must be > 0, got {config.spacing}")
    rng = random.Random(seed)
    step = 0.05
    path = _rounded(route_polyline(layout), config.turn_radius, step)
    seg = path[1:] - path[:-1]
    tangent = F.normalize(torch.cat([seg, seg[-1:]]), dim=1)
    n = len(path)
    lateral = _smooth_noise(n, step, config.correlation, config.lateral_sigma, rng)
    normal = torch.stack([-tangent[:, 1], tangent[:, 0]], 1)
    xy = path + lateral[:, None] * normal
    # Height: flat on each floor; on the ramp zone it rises one storey over the zone's length.
    rx0, ry0, _rx1, ry1 = layout.ramp_zone
    z = torch.zeros(n, dtype=torch.float64)
    level = 0
    on_ramp_prev = False
    for i in range(n):
        x, y = float(xy[i, 0]), float(xy[i, 1])
        on_ramp = x > rx0 and ry0 <= y <= ry1
        if on_ramp_prev and not on_ramp and y > ry1:
            level += 1
        frac = (y - ry0) / (ry1 - ry0) if on_ramp else 0.0
        z[i] = layout.floor_z(level) + frac * layout.floor_height
        on_ramp_prev = on_ramp
    # Arc length of the driven (offset) path; smooth the height so pitch changes gradually.
    dist = torch.cat(
        [torch.zeros(1, dtype=torch.float64), (xy[1:] - xy[:-1]).norm(dim=1).cumsum(0)]
    )
    k = int(1.0 / step)
    kern = torch.ones(1, 1, 2 * k + 1, dtype=torch.float64) / (2 * k + 1)
    z = F.conv1d(F.pad(z[None, None], (k, k), mode="replicate"), kern)[0, 0]
    # Frames: jittered spacing, a random phase.
    phase = rng.uniform(0, config.spacing)
    jitter = 1.0 + _smooth_noise(n, step, 20.0, 0.15, rng)
    target, s, picks = phase, 0.0, []
    prev = 0.0
    for i in range(n):
        s += float(dist[i] - prev) / max(0.5, float(jitter[i]))
        prev = float(dist[i])
        if s >= target:
            picks.append(i)
            target += config.spacing
    idx = torch.tensor(picks, dtype=torch.long)
    # Orientation: heading from the driven path, pitch from the slope, noise on all three.
    d_xy = torch.gradient(xy, dim=0)[0]
    heading = torch.atan2(d_xy[:, 1], d_xy[:, 0])
    slope = torch.atan(torch.gradient(z)[0] / torch.gradient(dist)[0].clamp_min(1e-6))
    deg = math.pi / 180
    heading = heading + _smooth_noise(
        n, step, config.correlation / 2, config.heading_sigma_deg * deg, rng
    )
    pitch = slope + _smooth_noise(n, step, config.correlation / 2, config.tilt_sigma_deg * deg, rng)
    roll = _smooth_noise(n, step, config.correlation / 2, config.tilt_sigma_deg * deg, rng)
    rot = matrix_from_ypr(heading[idx], -pitch[idx], roll[idx]).float()
    ground = torch.cat([xy[idx], z[idx, None]], 1).float()
    up = rot[:, :, 2]
    position = ground + config.rig_height * up
    lvl = torch.round(z[idx] / layout.floor_height).long().clamp(0, layout.floors - 1)
    return Trajectory(position, rot, lvl, dist[idx].float())
