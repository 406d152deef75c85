"""The renderer puts things where the pinhole projection says."""

from __future__ import annotations

import math

import pytest
import torch

from blindkit.downstream.pose import matrix_from_ypr
from blindkit.sim.carpark import (
    CarparkRenderer,
    Lighting,
    PinholeCamera,
    build_scene,
    camera_batch,
)
from blindkit.sim.carpark.cars import ParkedCar, car_boxes


def _slab_hit(o, d, lo, hi):
    """Reference ray-box test in plain Python."""
    t0, t1 = -math.inf, math.inf
    for a in range(3):
        if abs(d[a]) < 1e-12:
            if not lo[a] <= o[a] <= hi[a]:
                return None
            continue
        ta, tb = (lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    return t0 if t0 <= t1 and t0 > 0 else None


@pytest.fixture(scope="module")
def empty(layout):
    return build_scene(layout, [], Lighting())


def _look(cam, pos, target, size=64):
    dx, dy, dz = (target[i] - pos[i] for i in range(3))
    yaw = math.atan2(dy, dx)
    pitch = math.atan2(dz, math.hypot(dx, dy))
    rot = matrix_from_ypr(torch.tensor([yaw]), torch.tensor([-pitch]), torch.tensor([0.0]))
    return camera_batch(cam, rot, torch.tensor([pos]), torch.zeros(1, dtype=torch.long), size)


def test_pillar_appears_where_projected(layout, empty):
    cam = PinholeCamera("test", 60.0)
    xp, yp = layout.pillar_x[2], layout.pillar_y[1]
    half = layout.pillar_size / 2
    pos = (xp - 6.0, yp - 1.5, 1.3)
    views = _look(cam, pos, (xp, yp, 1.0))
    out = CarparkRenderer(empty, noise_std=0.0).render(views)
    fx, fy, cx, cy = views.intrinsics[0].tolist()
    r, t = views.rotation[0], views.position[0]
    lo, hi = (xp - half, yp - half, 0.0), (xp + half, yp + half, layout.ceiling)
    # The pillar's centre line projects to a column; a pixel there at mid-height sees the
    # pillar at the depth the reference ray-box test gives.
    centre = r.T @ (torch.tensor([xp, yp, 1.0]) - t)
    u, v = fx * centre[0] / centre[2] + cx, fy * centre[1] / centre[2] + cy
    col, row = int(u), int(v)
    d_cam = torch.tensor([(col + 0.5 - cx) / fx, (row + 0.5 - cy) / fy, 1.0])
    t_ref = _slab_hit(pos, (r @ d_cam).tolist(), lo, hi)
    assert t_ref is not None
    assert float(out.depth[0, row, col]) == pytest.approx(t_ref, abs=1e-3)
    # Columns well outside the pillar's projected width see farther things.
    corners = torch.tensor([[x, y, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    pc = (corners - t) @ r
    us = fx * pc[:, 0] / pc[:, 2] + cx
    left, right = int(us.min()) - 3, int(us.max()) + 3
    assert float(out.depth[0, row, left]) > t_ref + 1.0
    assert float(out.depth[0, row, right]) > t_ref + 1.0
    assert int(out.instance.max()) == 0  # no cars in this scene


def test_car_pixel_has_its_instance(layout):
    car = ParkedCar(
        floor=0,
        row=1,
        bay=5,
        shape=0,
        colour=(0.8, 0.1, 0.1),
        nose_in=True,
        dx=0.0,
        gap=0.3,
        uid=42,
    )
    scene = build_scene(layout, [car], Lighting())
    body = car_boxes(layout, car, 1)[0]
    centre = [(body.lo[i] + body.hi[i]) / 2 for i in range(3)]
    cam = PinholeCamera("test", 60.0)
    views = _look(cam, (centre[0] + 0.3, layout.aisle_y[0], 1.0), centre)
    out = CarparkRenderer(scene, noise_std=0.0).render(views)
    h = out.instance.shape[-1] // 2
    assert int(out.instance[0, h, h]) == 1
    assert scene.car_uid[1] == 42
    assert float(out.class_mask[0, 0, h, h]) == 1.0


def test_floor_depth_matches_plane_intersection(layout, empty):
    cam = PinholeCamera("test", 60.0)
    pos = (20.0, layout.aisle_y[0], 1.45)
    views = _look(cam, pos, (24.0, layout.aisle_y[0], 0.0))
    out = CarparkRenderer(empty, noise_std=0.0).render(views)
    fx, fy, cx, cy = views.intrinsics[0].tolist()
    r = views.rotation[0]
    row, col = 60, 32
    d = r @ torch.tensor([(col + 0.5 - cx) / fx, (row + 0.5 - cy) / fy, 1.0])
    assert float(out.depth[0, row, col]) == pytest.approx(-pos[2] / float(d[2]), rel=1e-4)
