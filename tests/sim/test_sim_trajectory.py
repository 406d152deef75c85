from __future__ import annotations

import pytest
import torch

from blindkit.downstream.pose import quat_to_matrix
from blindkit.sim.carpark import (
    DEFAULT_RIG,
    CarparkLayout,
    TrajectoryConfig,
    camera_batch,
    drive,
    world_poses,
)
from blindkit.sim.carpark.scene import RunSpec, SimError


def test_route_climbs_every_floor_inside_the_building():
    lay = CarparkLayout(floors=3)
    traj = drive(lay, TrajectoryConfig(spacing=1.0), seed=2)
    assert traj.level.tolist() == sorted(traj.level.tolist())
    assert set(traj.level.tolist()) == {0, 1, 2}
    x, y = traj.position[:, 0], traj.position[:, 1]
    assert bool(((x > 0) & (x < lay.width) & (y > 0) & (y < lay.depth)).all())
    step = (traj.position[1:] - traj.position[:-1]).norm(dim=1)
    assert 0.6 < float(step.median()) < 1.4
    # Each aisle is driven: frames near both aisle centre lines on every floor.
    for k in range(3):
        on = traj.level == k
        for yc in lay.aisle_y:
            assert bool(((y - yc).abs() < 1.0)[on].any())


def test_world_poses_are_unit_quaternions_matching_the_rotation():
    lay = CarparkLayout(floors=2)
    traj = drive(lay, TrajectoryConfig(spacing=2.0), seed=2)
    views = camera_batch(DEFAULT_RIG[0], traj.rotation, traj.position, traj.level, 32)
    pos, q = world_poses(views, map_yaw_deg=0.0)
    assert torch.allclose(q.norm(dim=1), torch.ones(len(q)), atol=1e-5)
    assert bool((q[:, 0] >= 0).all())
    assert torch.allclose(quat_to_matrix(q), views.body_rotation(), atol=1e-4)
    assert torch.allclose(pos, views.position)
    # Pitch and roll stay slight: the body z axis stays near vertical on flat floors.
    storeys = (traj.position[:, 2] - 1.45) / lay.floor_height
    flat = (storeys - storeys.round()).abs() < 0.01
    up = views.body_rotation()[:, 2, 2]
    assert float(up[flat].min()) > 0.98


def test_bad_run_name_is_a_clear_error():
    with pytest.raises(SimError, match="D<day>T<trial>"):
        RunSpec.parse("day1")
