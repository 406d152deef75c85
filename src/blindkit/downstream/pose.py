"""Pose math: unit quaternions, rotation matrices and the log-quaternion.

Quaternions are ``(..., 4)`` tensors ordered ``(w, x, y, z)`` (Hamilton convention) and
rotate vectors by ``v' = q v q*``. The log-quaternion of a unit quaternion
``q = (cos t, sin t * u)`` is the 3-vector ``t * u`` (t is half the rotation angle); it is
defined for the hemisphere ``w >= 0`` that :func:`quat_hemisphere` enforces, so ``q`` and
``-q`` (the same rotation) have one log.

Example:
    >>> import torch
    >>> q = quat_from_axis_angle(torch.tensor([0.0, 0.0, 1.0]), torch.tensor(0.5))
    >>> torch.allclose(quat_exp(quat_log(q)), q, atol=1e-6)
    True
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = [
    "matrix_from_ypr",
    "matrix_to_quat",
    "quat_angle_deg",
    "quat_conjugate",
    "quat_exp",
    "quat_from_axis_angle",
    "quat_hemisphere",
    "quat_log",
    "quat_multiply",
    "quat_normalize",
    "quat_rotate",
    "quat_to_matrix",
    "rot_z",
]

_EPS = 1e-8


def quat_normalize(q: Tensor) -> Tensor:
    """Scale ``q`` to unit norm."""
    return F.normalize(q, dim=-1, eps=_EPS)


def quat_hemisphere(q: Tensor) -> Tensor:
    """Flip quaternions with ``w < 0`` so that every one lies on the ``w >= 0`` hemisphere."""
    return torch.where(q[..., :1] < 0, -q, q)


def quat_conjugate(q: Tensor) -> Tensor:
    """The conjugate ``(w, -x, -y, -z)``, the inverse rotation of a unit quaternion."""
    return q * q.new_tensor([1.0, -1.0, -1.0, -1.0])


def quat_multiply(a: Tensor, b: Tensor) -> Tensor:
    """The Hamilton product ``a * b`` (apply ``b`` first, then ``a``)."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def quat_rotate(q: Tensor, v: Tensor) -> Tensor:
    """Rotate ``(..., 3)`` vectors ``v`` by unit quaternions ``q``."""
    return (quat_to_matrix(q) @ v.unsqueeze(-1)).squeeze(-1)


def quat_from_axis_angle(axis: Tensor, angle: Tensor) -> Tensor:
    """Unit quaternion of a rotation by ``angle`` radians about ``axis`` (normalised here)."""
    axis = F.normalize(axis, dim=-1, eps=_EPS)
    half = 0.5 * angle.unsqueeze(-1)
    return torch.cat([torch.cos(half), torch.sin(half) * axis], -1)


def quat_to_matrix(q: Tensor) -> Tensor:
    """``(..., 3, 3)`` rotation matrices of (normalised) quaternions."""
    w, x, y, z = quat_normalize(q).unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        -1,
    ).reshape(*q.shape[:-1], 3, 3)


def matrix_to_quat(m: Tensor) -> Tensor:
    """Unit quaternions (``w >= 0``) of ``(..., 3, 3)`` rotation matrices.

    Uses the largest of the four candidate denominators per matrix (Shepperd's method), so
    it is stable for every rotation, including half turns.
    """
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    cands = torch.stack([trace, m00, m11, m22], -1)
    best = cands.argmax(-1)
    # Four candidate quaternions, each scaled by 4 * its pivot component.
    r = torch.sqrt(
        (
            1
            + torch.stack(
                [trace, 2 * m00 - trace, 2 * m11 - trace, 2 * m22 - trace],
                -1,
            )
        ).clamp_min(_EPS)
    )
    m01, m02, m10, m12, m20, m21 = (
        m[..., 0, 1],
        m[..., 0, 2],
        m[..., 1, 0],
        m[..., 1, 2],
        m[..., 2, 0],
        m[..., 2, 1],
    )
    q_w = torch.stack([r[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01], -1) / (2 * r[..., :1])
    q_x = torch.stack([m21 - m12, r[..., 1] ** 2, m01 + m10, m02 + m20], -1) / (2 * r[..., 1:2])
    q_y = torch.stack([m02 - m20, m01 + m10, r[..., 2] ** 2, m12 + m21], -1) / (2 * r[..., 2:3])
    q_z = torch.stack([m10 - m01, m02 + m20, m12 + m21, r[..., 3] ** 2], -1) / (2 * r[..., 3:4])
    all_q = torch.stack([q_w, q_x, q_y, q_z], -2)  # (..., 4 candidates, 4)
    q = torch.gather(all_q, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    return quat_hemisphere(quat_normalize(q))


def quat_log(q: Tensor) -> Tensor:
    """Log-quaternion ``theta * u`` of unit quaternions, taken on the ``w >= 0`` hemisphere.

    Args:
        q: ``(..., 4)`` quaternions; normalised and moved to ``w >= 0`` first.

    Returns:
        ``(..., 3)``, with norm in ``[0, pi/2]``.
    """
    q = quat_hemisphere(quat_normalize(q))
    w, v = q[..., :1], q[..., 1:]
    norm_v = v.norm(dim=-1, keepdim=True)
    theta = torch.atan2(norm_v, w)
    # theta / sin(theta) * v ... with sin(theta) = |v|; the ratio -> 1 as |v| -> 0.
    scale = torch.where(norm_v > 1e-6, theta / norm_v.clamp_min(1e-12), 1.0 / w.clamp_min(1e-12))
    return scale * v


def quat_exp(w: Tensor) -> Tensor:
    """Inverse of :func:`quat_log`: ``(..., 3)`` log-quaternions to unit quaternions."""
    theta = w.norm(dim=-1, keepdim=True)
    # sin(theta) / theta, with its Taylor expansion near zero (smooth gradients at 0).
    sinc = torch.where(
        theta > 1e-4, torch.sin(theta) / theta.clamp_min(1e-12), 1.0 - theta * theta / 6.0
    )
    return torch.cat([torch.cos(theta), sinc * w], -1)


def quat_angle_deg(a: Tensor, b: Tensor) -> Tensor:
    """Angle in degrees of the rotation between ``a`` and ``b`` (sign of q ignored).

    For unit quaternions at 4-D angle ``phi`` the rotation angle is ``2 phi``, and ``phi / 2``
    is ``atan2(|a - b|, |a + b|)``. Unlike ``acos`` of the dot product, which cannot resolve
    angles under about 0.04 degrees in float32 (``acos(1 - eps)`` is ``sqrt(2 eps)``), this is
    exact at 0 and accurate everywhere.
    """
    a, b = quat_normalize(a), quat_normalize(b)
    b = torch.where((a * b).sum(-1, keepdim=True) < 0, -b, b)  # q and -q are one rotation
    half = torch.atan2((a - b).norm(dim=-1), (a + b).norm(dim=-1))
    return torch.rad2deg(4 * half)


def rot_z(angle: Tensor) -> Tensor:
    """``(..., 3, 3)`` rotations by ``angle`` radians about +z."""
    c, s = torch.cos(angle), torch.sin(angle)
    z, o = torch.zeros_like(angle), torch.ones_like(angle)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(*angle.shape, 3, 3)


def matrix_from_ypr(yaw: Tensor, pitch: Tensor, roll: Tensor) -> Tensor:
    """Body-to-world rotations ``Rz(yaw) Ry(pitch) Rx(roll)`` (radians).

    With a body frame x forward, y left, z up, a positive pitch points the nose down (the
    right-hand rule about y); callers that want "nose up" pass ``-pitch``.
    """
    cy, sy = torch.cos(yaw), torch.sin(yaw)
    cp, sp = torch.cos(pitch), torch.sin(pitch)
    cr, sr = torch.cos(roll), torch.sin(roll)
    m = torch.stack(
        [
            cy * cp,
            cy * sp * sr - sy * cr,
            cy * sp * cr + sy * sr,
            sy * cp,
            sy * sp * sr + cy * cr,
            sy * sp * cr - cy * sr,
            -sp,
            cp * sr,
            cp * cr,
        ],
        -1,
    )
    return m.reshape(*yaw.shape, 3, 3)
