"""Pinhole cameras, the vehicle's three-camera rig, and world poses.

Frames: the *building* frame (metres, x east, y north, z up) is what the renderer draws in.
The *world* (map) frame of the poses is the building frame turned by ``map_yaw`` about z:
with the default 45 degrees the quaternion hemisphere boundary (heading +-180 degrees, where
``w`` changes sign) falls inside a turn instead of along an aisle, so log-quaternion targets
are continuous along every straight. A camera's *body* frame is x forward along the optical
axis, y left, z up; its OpenCV frame (x right, y down, z forward) is what rays are cast in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch
from torch import Tensor

from blindkit.downstream.pose import matrix_from_ypr, matrix_to_quat, rot_z
from blindkit.sim.carpark.scene import SimError

__all__ = [
    "BODY_TO_CV",
    "DEFAULT_RIG",
    "CameraBatch",
    "PinholeCamera",
    "at_height",
    "camera_batch",
    "find_camera",
    "world_poses",
]

#: Columns are the OpenCV camera axes (right, down, forward) in body coordinates (FLU).
BODY_TO_CV = torch.tensor([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera on the vehicle.

    Args:
        name: camera name (``left``, ``right``, ``centre``).
        hfov_deg: horizontal field of view.
        offset: position on the vehicle (forward, left, up) from the rig origin, metres.
        yaw_deg: heading relative to the vehicle, positive to the left.
        pitch_deg: elevation, positive up.
    """

    name: str
    hfov_deg: float
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0

    def intrinsics(self, width: int, height: int) -> tuple[float, float, float, float]:
        """``(fx, fy, cx, cy)`` in pixels for a ``width x height`` image (square pixels)."""
        if not 1.0 < self.hfov_deg < 179.0:
            raise SimError(
                f"camera {self.name!r}: hfov_deg must be in (1, 179), got {self.hfov_deg}"
            )
        f = (width / 2) / math.tan(math.radians(self.hfov_deg) / 2)
        return (f, f, width / 2, height / 2)

    def mount(self) -> Tensor:
        """``(3, 3)`` camera-body-to-vehicle rotation."""
        yaw = torch.tensor(math.radians(self.yaw_deg))
        pitch = torch.tensor(-math.radians(self.pitch_deg))
        return matrix_from_ypr(yaw, pitch, torch.tensor(0.0))


#: The paper's vehicle: two narrow front cameras (left, right) and a wide centre one.
DEFAULT_RIG: tuple[PinholeCamera, ...] = (
    PinholeCamera("left", 50.0, (0.0, 0.45, 0.0), yaw_deg=15.0, pitch_deg=2.0),
    PinholeCamera("right", 50.0, (0.0, -0.45, 0.0), yaw_deg=-15.0, pitch_deg=2.0),
    PinholeCamera("centre", 100.0, (0.1, 0.0, 0.05), yaw_deg=0.0, pitch_deg=2.0),
)


def at_height(camera: PinholeCamera, height: float, rig_height: float) -> PinholeCamera:
    """``camera`` mounted ``height`` metres above the road instead of on the rig's own mount.

    Only the offset's up component changes (to ``height - rig_height``, the rig origin being
    ``rig_height`` over the road); the route, the heading and the other cameras stay, so a
    lower camera sees the very same drive from lower down.

    Args:
        camera: a rig camera.
        height: metres above the road, in ``(0, 2.5]`` (under the 2.7 m clear ceiling).
        rig_height: the rig origin's height (``TrajectoryConfig.rig_height``).
    """
    if not 0.0 < height <= 2.5:
        raise SimError(f"camera_height must be in (0, 2.5] metres, got {height}")
    fwd, left, _ = camera.offset
    return replace(camera, offset=(fwd, left, height - rig_height))


def find_camera(name: str, rig: tuple[PinholeCamera, ...] = DEFAULT_RIG) -> PinholeCamera:
    """The rig camera called ``name``; raises :class:`SimError` listing the names."""
    for cam in rig:
        if cam.name == name:
            return cam
    raise SimError(f"unknown camera {name!r}; the rig has {', '.join(c.name for c in rig)}")


@dataclass
class CameraBatch:
    """``F`` camera views for the renderer (building frame).

    Attributes:
        rotation: ``(F, 3, 3)`` OpenCV-camera-to-building rotations.
        position: ``(F, 3)`` optical centres.
        intrinsics: ``(F, 4)`` ``fx, fy, cx, cy``.
        level: ``(F,)`` the storey each view is on (selects the geometry drawn).
        width: image width.
        height: image height.
    """

    rotation: Tensor
    position: Tensor
    intrinsics: Tensor
    level: Tensor
    width: int
    height: int

    def __len__(self) -> int:
        return int(self.position.shape[0])

    def subset(self, idx: slice | Tensor) -> CameraBatch:
        """The views at ``idx``."""
        return CameraBatch(
            self.rotation[idx],
            self.position[idx],
            self.intrinsics[idx],
            self.level[idx],
            self.width,
            self.height,
        )

    def body_rotation(self) -> Tensor:
        """``(F, 3, 3)`` camera-body (FLU) to building rotations."""
        return self.rotation @ BODY_TO_CV.to(self.rotation).T


def camera_batch(
    camera: PinholeCamera,
    vehicle_rotation: Tensor,
    vehicle_position: Tensor,
    level: Tensor,
    width: int,
    height: int | None = None,
) -> CameraBatch:
    """Views of one rig camera along vehicle poses.

    Args:
        camera: the camera.
        vehicle_rotation: ``(F, 3, 3)`` vehicle (FLU) to building rotations.
        vehicle_position: ``(F, 3)`` rig origins.
        level: ``(F,)`` storey of each pose.
        width: image width.
        height: image height (default: ``width``).
    """
    height = width if height is None else height
    mount = camera.mount().to(vehicle_rotation)
    r_body = vehicle_rotation @ mount
    off = torch.tensor(camera.offset, dtype=vehicle_rotation.dtype, device=vehicle_rotation.device)
    pos = vehicle_position + (vehicle_rotation @ off)
    k = torch.tensor(camera.intrinsics(width, height), dtype=vehicle_rotation.dtype)
    return CameraBatch(
        rotation=r_body @ BODY_TO_CV.to(r_body),
        position=pos,
        intrinsics=k.expand(len(pos), 4).clone(),
        level=level.long(),
        width=width,
        height=height,
    )


def world_poses(cams: CameraBatch, map_yaw_deg: float = 45.0) -> tuple[Tensor, Tensor]:
    """Camera poses in the world (map) frame.

    Returns:
        ``(F, 3)`` positions and ``(F, 4)`` unit quaternions ``(w, x, y, z)``, ``w >= 0``, of
        the camera-body-to-world rotations.
    """
    turn = rot_z(torch.tensor(math.radians(map_yaw_deg), dtype=cams.position.dtype))
    pos = cams.position @ turn.T
    quat = matrix_to_quat(turn @ cams.body_rotation())
    return pos, quat
