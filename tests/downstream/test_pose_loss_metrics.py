from __future__ import annotations

import math

import pytest
import torch

from blindkit.downstream import HomoscedasticPoseLoss, median, pose_errors
from blindkit.downstream.pose import quat_from_axis_angle


def test_homoscedastic_loss_value_and_gradients():
    loss = HomoscedasticPoseLoss()
    assert float(loss.s_x) == 0.0 and float(loss.s_q) == -3.0
    g = torch.Generator().manual_seed(0)
    pt = torch.randn(5, 3, generator=g, requires_grad=True)
    pq = torch.randn(5, 3, generator=g, requires_grad=True)
    tt, tq = torch.randn(5, 3, generator=g), torch.randn(5, 3, generator=g)
    total, l_t, _l_q = loss(pt, pq, tt, tq)
    ref_t = (pt - tt).abs().sum(1).mean()
    ref_q = (pq - tq).abs().sum(1).mean()
    assert float(l_t) == pytest.approx(float(ref_t))
    assert float(total) == pytest.approx(
        float(ref_t) + 0.0 + float(ref_q) * math.exp(3.0) - 3.0, rel=1e-6
    )
    total.backward()
    # dL/ds = 1 - L e^-s: the weights move towards s = log L.
    assert float(loss.s_x.grad) == pytest.approx(1 - float(ref_t), rel=1e-5)
    assert float(loss.s_q.grad) == pytest.approx(1 - float(ref_q) * math.exp(3.0), rel=1e-5)
    # dL/dpred_t = e^-s_x sign(residual) / B, dL/dpred_q = e^-s_q sign(residual) / B.
    assert torch.allclose(pt.grad, torch.sign(pt - tt).detach() / 5)
    assert torch.allclose(pq.grad, torch.sign(pq - tq).detach() * math.exp(3.0) / 5, rtol=1e-5)


def test_fixed_weights_do_not_learn():
    loss = HomoscedasticPoseLoss(learnable=False)
    assert not loss.s_x.requires_grad and not loss.s_q.requires_grad


def test_median_error_by_hand():
    assert median(torch.tensor([4.0, 1.0, 3.0, 2.0])) == 2.5
    assert median(torch.tensor([5.0, 1.0, 3.0])) == 3.0
    with pytest.raises(ValueError, match="empty"):
        median(torch.tensor([]))
    true_t = torch.tensor([[0.0, 0, 0], [1, 1, 1], [2, 0, 0], [0, 0, 5]])
    pred_t = torch.tensor([[3.0, 4, 0], [1, 1, 3], [2, 1, 0], [0, 0, 0]])  # errors 5, 2, 1, 5
    q = torch.tensor([[1.0, 0, 0, 0]]).expand(4, 4)
    turn = quat_from_axis_angle(
        torch.tensor([1.0, 0, 0]), torch.tensor([0.0, math.pi / 2, math.pi, -math.pi / 2])
    )
    e = pose_errors(pred_t, turn, true_t, q)
    s = e.summary()
    assert s["median_t"] == pytest.approx(3.5)  # (2 + 5) / 2
    assert s["mean_t"] == pytest.approx(13 / 4)
    assert s["median_t2d"] == pytest.approx(0.5)  # 2-D errors 5, 0, 1, 0: (0 + 1) / 2
    assert s["median_rot"] == pytest.approx(90.0, abs=1e-3)  # 0, 90, 180, 90
    with pytest.raises(ValueError, match="positions"):
        pose_errors(pred_t[:, :2], turn, true_t, q)
