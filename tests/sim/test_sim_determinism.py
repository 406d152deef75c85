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


def _views(layout, size=48, n=6):
    traj = drive(layout, TrajectoryConfig(spacing=3.0), seed=5)
    pick = torch.linspace(0, len(traj) - 1, n).long()
    return camera_batch(DEFAULT_RIG[2], traj.rotation, traj.position, traj.level, size).subset(pick)


def test_same_seed_same_pixels(layout):
    views = _views(layout)
    a = CarparkRenderer(run_scene(layout, "D1T1", seed=3)).render(views, seed=11)
    b = CarparkRenderer(run_scene(layout, "D1T1", seed=3)).render(views, seed=11)
    assert torch.equal(a.rgb, b.rgb)
    assert torch.equal(a.instance, b.instance)
    assert torch.equal(a.depth, b.depth)


def test_noise_seed_changes_only_the_noise(layout):
    views = _views(layout)
    r = CarparkRenderer(run_scene(layout, "D1T1"))
    a, b = r.render(views, seed=1), r.render(views, seed=2)
    assert torch.equal(a.instance, b.instance)
    diff = (a.rgb - b.rgb).abs()
    assert 0.003 < float(diff.mean()) < 0.03  # sensor noise only (std 0.01 per pixel)


def test_trajectory_is_seeded(layout):
    a = drive(layout, TrajectoryConfig(), seed=4)
    b = drive(layout, TrajectoryConfig(), seed=4)
    c = drive(layout, TrajectoryConfig(), seed=5)
    assert torch.equal(a.position, b.position) and torch.equal(a.rotation, b.rotation)
    assert len(a) != len(c) or not torch.allclose(a.position, c.position)


def test_runs_of_a_day_share_most_cars_and_days_share_none(layout):
    d1t1 = set(run_scene(layout, "D1T1").car_uid.values())
    d1t2 = set(run_scene(layout, "D1T2").car_uid.values())
    d2t1 = set(run_scene(layout, "D2T1").car_uid.values())
    assert len(d1t1 & d1t2) > 0.7 * len(d1t1)
    assert len(d1t1 & d2t1) == 0
    assert len(d2t1) > 0.5 * len(d1t1)


def test_days_have_different_light(layout):
    a = run_scene(layout, "D1T1").lighting
    b = run_scene(layout, "D1T2").lighting
    c = run_scene(layout, "D2T1").lighting
    assert a == b
    assert a != c
