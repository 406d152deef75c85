"""Masks, instances and RGB agree: cars change exactly the pixels their masks cover."""

from __future__ import annotations

import torch

from blindkit.sim.carpark import (
    DEFAULT_RIG,
    CarparkRenderer,
    TrajectoryConfig,
    camera_batch,
    drive,
    run_scene,
)


def test_cars_change_only_masked_pixels(layout):
    scene = run_scene(layout, "D1T2", occupancy=0.9)
    traj = drive(layout, TrajectoryConfig(spacing=2.0), seed=1)
    pick = torch.linspace(0, len(traj) - 1, 8).long()
    views = camera_batch(DEFAULT_RIG[0], traj.rotation, traj.position, traj.level, 48).subset(pick)
    r = CarparkRenderer(scene)
    full = r.render(views, cars=True, seed=9)
    empty = r.render(views, cars=False, seed=9)
    m = full.class_mask.bool().expand_as(full.rgb)
    assert m.any(), "the views should see parked cars"
    assert torch.equal(full.rgb[~m], empty.rgb[~m])
    assert float((full.rgb[m] - empty.rgb[m]).abs().mean()) > 0.02
    assert int(empty.instance.max()) == 0 and float(empty.class_mask.sum()) == 0
    assert torch.equal(full.class_mask[:, 0] > 0, full.instance > 0)
    ids = set(torch.unique(full.instance).tolist()) - {0}
    assert ids <= set(scene.car_uid)
    # Depth agrees too: a car is in front of what it hides.
    mm = m[:, 0]
    assert bool((full.depth[mm] <= empty.depth[mm] + 1e-4).all())
