from __future__ import annotations

import math

import torch

from blindkit.downstream.pose import (
    matrix_from_ypr,
    matrix_to_quat,
    quat_angle_deg,
    quat_exp,
    quat_from_axis_angle,
    quat_hemisphere,
    quat_log,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_to_matrix,
)


def _random_quats(n=2000, seed=0):
    g = torch.Generator().manual_seed(seed)
    return quat_hemisphere(quat_normalize(torch.randn(n, 4, generator=g, dtype=torch.float64)))


def test_quaternion_matrix_round_trip_including_half_turns():
    q = _random_quats()
    half = torch.stack(
        [
            quat_from_axis_angle(torch.tensor(a, dtype=torch.float64), torch.tensor(math.pi))
            for a in ([1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [1.0, -1, 0.5])
        ]
    )
    q = torch.cat([q, quat_hemisphere(half)])
    m = quat_to_matrix(q)
    assert torch.allclose(
        m @ m.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand_as(m), atol=1e-10
    )
    back = matrix_to_quat(m)
    assert float(quat_angle_deg(back, q).max()) < 1e-5
    assert torch.allclose(quat_to_matrix(back), m, atol=1e-10)


def test_log_exp_round_trip_and_hemisphere():
    q = _random_quats()
    w = quat_log(q)
    assert float(w.norm(dim=-1).max()) <= math.pi / 2 + 1e-9
    assert torch.allclose(quat_exp(w), q, atol=1e-10)
    # q and -q are one rotation and have one log.
    assert torch.allclose(quat_log(-q), w, atol=1e-10)
    # Near the identity the log is the half-angle axis vector.
    small = quat_from_axis_angle(
        torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), torch.tensor(1e-7)
    )
    assert torch.allclose(quat_log(small), torch.tensor([0.0, 0.0, 0.5e-7], dtype=torch.float64))


def test_rotation_conventions():
    q = quat_from_axis_angle(torch.tensor([0.0, 0.0, 1.0]), torch.tensor(math.pi / 2))
    assert torch.allclose(
        quat_rotate(q, torch.tensor([1.0, 0.0, 0.0])), torch.tensor([0.0, 1.0, 0.0]), atol=1e-6
    )
    assert float(quat_angle_deg(q, torch.tensor([1.0, 0, 0, 0]))) == pytest_approx(90.0)
    a, b = _random_quats(50, 1), _random_quats(50, 2)
    assert torch.allclose(
        quat_to_matrix(quat_multiply(a, b)), quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-10
    )
    yaw = torch.tensor([0.3])
    m = matrix_from_ypr(yaw, torch.zeros(1), torch.zeros(1))
    assert torch.allclose(
        matrix_to_quat(m), quat_from_axis_angle(torch.tensor([0.0, 0, 1]), yaw), atol=1e-6
    )


def pytest_approx(v):
    import pytest

    return pytest.approx(v, abs=1e-3)


def test_rotation_angle_is_exact_at_zero_and_resolves_small_angles():
    q = _random_quats().float()
    # One rotation, either sign: exactly zero (acos of the dot gave up to ~0.04 degrees here).
    assert float(quat_angle_deg(q, q).abs().max()) == 0.0
    assert float(quat_angle_deg(q, -q).abs().max()) == 0.0
    axis = torch.tensor([0.0, 0.0, 1.0])
    for deg in (0.001, 0.01, 1.0, 90.0, 179.0):
        r = quat_from_axis_angle(axis, torch.tensor(math.radians(deg)))
        got = float(quat_angle_deg(quat_multiply(q, r), q).max())
        assert abs(got - deg) < 1e-3 * max(deg, 1.0), (deg, got)
