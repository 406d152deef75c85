"""Car sensitivity: zero for a model that sees only car-free pixels, positive for one that sees cars."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from blindkit.downstream import PoseHead, PoseRegressionTask
from blindkit.experiments.carpark_stages import car_sensitivity
from blindkit.sim.carpark import (
    DEFAULT_RIG,
    CarparkLayout,
    CarparkRenderer,
    RunSpec,
    TrajectoryConfig,
    camera_batch,
    drive,
    run_scene,
    world_poses,
)


class MaskedEncoder(nn.Module):
    """A hand-made encoder of ``(RGB, car mask)`` inputs; ``ignore_cars`` zeroes the car pixels."""

    latent_channels = 6

    def __init__(self, ignore_cars: bool) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.conv = nn.Conv2d(3, 6, 4, 4)
        self.ignore_cars = ignore_cars

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rgb, cars = x[:, :3], x[:, 3:4]
        return self.conv(rgb * (1 - cars) if self.ignore_cars else rgb)


@pytest.fixture(scope="module")
def two_car_draws():
    """The same views rendered with D1T1's cars and with D1T3's (every car redrawn)."""
    torch.set_num_threads(1)
    layout = CarparkLayout(floors=2)
    traj = drive(layout, TrajectoryConfig(spacing=4.0), seed=3)
    pick = torch.linspace(0, len(traj) - 1, 8).long()
    views = camera_batch(DEFAULT_RIG[2], traj.rotation, traj.position, traj.level, 32).subset(pick)
    t, q = world_poses(views)
    a = CarparkRenderer(run_scene(layout, "D1T1")).render(views, seed=7)
    b = CarparkRenderer(run_scene(layout, RunSpec(1, 3, churn=1.0, route=1))).render(views, seed=7)
    union = torch.maximum(a.class_mask, b.class_mask)  # the car pixels of either draw
    assert float(union.mean()) > 0.02  # the views do see cars

    def frames(rgb):
        return [
            {
                "image": torch.cat([rgb[i], union[i]]),
                "translation": t[i],
                "quaternion": q[i],
                "floor": views.level[i],
            }
            for i in range(len(t))
        ]

    return frames(a.rgb), frames(b.rgb)


def _model(ignore_cars: bool) -> PoseRegressionTask:
    torch.manual_seed(1)
    return PoseRegressionTask(MaskedEncoder(ignore_cars), PoseHead(6, channels=8, hidden=16)).eval()


def test_a_model_that_ignores_the_cars_scores_exactly_zero(two_car_draws):
    sens = car_sensitivity(_model(ignore_cars=True), *two_car_draws)
    assert sens == {"median_t": 0.0, "median_t2d": 0.0, "median_rot": 0.0}


def test_a_model_that_sees_the_cars_moves(two_car_draws):
    sens = car_sensitivity(_model(ignore_cars=False), *two_car_draws)
    assert sens["median_t"] > 0 and sens["median_rot"] > 0


def test_other_views_are_refused(two_car_draws):
    a, b = two_car_draws
    with pytest.raises(ValueError, match="same views"):
        car_sensitivity(_model(ignore_cars=True), a, b[::-1])
