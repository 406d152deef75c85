"""A multi-storey car park with parked cars as distractors, rendered by ray casting in torch.

Example:
    >>> from blindkit.sim.carpark import CarparkLayout, run_scene, CarparkRenderer
    >>> scene = run_scene(CarparkLayout(floors=2), "D1T1")
    >>> scene.num_cars > 0
    True
"""

from blindkit.sim.carpark.camera import (
    BODY_TO_CV,
    DEFAULT_RIG,
    CameraBatch,
    PinholeCamera,
    camera_batch,
    find_camera,
    world_poses,
)
from blindkit.sim.carpark.cars import CAR_SHAPES, PALETTE, ParkedCar, derive_seed
from blindkit.sim.carpark.layout import CarparkLayout, Material
from blindkit.sim.carpark.render import CarparkRenderer, RenderOutput
from blindkit.sim.carpark.scene import Lighting, RunSpec, Scene, SimError, build_scene, run_scene
from blindkit.sim.carpark.trajectory import Trajectory, TrajectoryConfig, drive

__all__ = [
    "BODY_TO_CV",
    "CAR_SHAPES",
    "DEFAULT_RIG",
    "PALETTE",
    "CameraBatch",
    "CarparkLayout",
    "CarparkRenderer",
    "Lighting",
    "Material",
    "ParkedCar",
    "PinholeCamera",
    "RenderOutput",
    "RunSpec",
    "Scene",
    "SimError",
    "Trajectory",
    "TrajectoryConfig",
    "build_scene",
    "camera_batch",
    "derive_seed",
    "drive",
    "find_camera",
    "run_scene",
    "world_poses",
]
