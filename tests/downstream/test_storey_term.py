"""The storey term: a cross-entropy on the head's storey logits and heights anchored on the
predicted storey; clear errors for labels and storeys the head or the data do not have."""

from __future__ import annotations

import lightning.pytorch as pl
import pytest
import torch
from torch import nn

from blindkit.downstream import (
    LatentFrames,
    PoseHead,
    PoseNetTask,
    PoseRegressionTask,
    storey_heights,
)

STOREYS, HEIGHT = 6, 3.0


def _frames(n: int, seed: int) -> LatentFrames:
    """Latents whose first channel carries the storey (faintly, with noise) and the rest x, y."""
    g = torch.Generator().manual_seed(seed)
    floor = torch.randint(0, STOREYS, (n,), generator=g)
    xy = torch.rand(n, 2, generator=g) * 20
    z = HEIGHT * floor + 1.5 + 0.3 * torch.rand(n, generator=g)
    lat = 0.1 * torch.randn(n, 4, 4, 4, generator=g)
    lat[:, 0] += (floor.float() / STOREYS)[:, None, None]
    lat[:, 1] += (xy[:, 0] / 20)[:, None, None]
    lat[:, 2] += (xy[:, 1] / 20)[:, None, None]
    t = torch.cat([xy, z[:, None]], 1)
    q = torch.tensor([1.0, 0, 0, 0]).expand(n, 4).clone()
    return LatentFrames(lat.half(), {"translation": t, "quaternion": q, "floor": floor})


def _task(storey_weight: float, **kw) -> PoseRegressionTask:
    head = PoseHead(4, channels=16, hidden=32, dropout=0.0, pool=1, storeys=STOREYS)
    return PoseRegressionTask(nn.Identity(), head, lr=3e-3, storey_weight=storey_weight, **kw)


def _fit(task: PoseRegressionTask, train: LatentFrames, trainer, epochs: int = 30):
    pl.seed_everything(0, verbose=False)
    t = train.items["translation"]
    task.set_translation_stats(t.mean(0), t.std(0))
    if task.storey_anchor:
        task.set_storey_heights(storey_heights(train.items["floor"], t, STOREYS))
    loader = torch.utils.data.DataLoader(train, batch_size=32, shuffle=True)
    trainer(max_epochs=epochs).fit(task, loader)
    return task.eval()


@torch.no_grad()
def _storey_rate(task: PoseRegressionTask, data: LatentFrames) -> float:
    b = {"latent": data.latents, **data.items}
    t, _ = task.predict_pose(b)
    return float(((t[:, 2] - b["translation"][:, 2]).abs() < HEIGHT / 2).float().mean())


def test_the_storey_term_finds_the_storey_on_held_out_frames(quiet_trainer):
    train, test = _frames(384, 0), _frames(256, 1)
    task = _fit(_task(10.0), train, quiet_trainer)
    assert _storey_rate(task, test) > 0.9
    # Without the cross-entropy the logits get no gradient (the anchor takes their argmax):
    # the storey is then a guess, near 1/6.
    blind = _fit(_task(0.0), train, quiet_trainer)
    assert _storey_rate(blind, test) < 0.4


def test_anchored_height_is_the_storey_height_plus_the_head_output():
    task = _task(1.0)
    task.set_translation_stats(torch.zeros(3), torch.ones(3))
    task.set_storey_heights(torch.arange(STOREYS, dtype=torch.float) * 10)
    t_norm = torch.tensor([[1.0, 2.0, 0.25], [0.0, 0.0, -0.5]])
    logits = torch.zeros(2, STOREYS)
    logits[0, 3], logits[1, 5] = 1.0, 1.0
    t = task.translation(t_norm, logits)
    assert torch.allclose(t, torch.tensor([[1.0, 2.0, 30.25], [0.0, 0.0, 49.5]]))
    # training anchors on the true storey, not the predicted one
    t = task.translation(t_norm, logits, storey=torch.tensor([0, 1]))
    assert torch.allclose(t[:, 2], torch.tensor([0.25, 9.5]))
    # storey_anchor=False keeps the regressed height
    free = _task(1.0, storey_anchor=False)
    free.set_translation_stats(torch.zeros(3), torch.ones(3))
    assert torch.equal(free.translation(t_norm, logits), t_norm)


def test_storey_errors_name_the_label_and_the_storeys(quiet_trainer):
    with pytest.raises(ValueError, match="storeys must be 0"):
        PoseHead(4, storeys=1)
    task = _task(1.0)
    with pytest.raises(ValueError, match=r"storeys \[2, 5\] have no training frames"):
        task.set_storey_heights(storey_heights(torch.tensor([0, 1, 3, 4]), torch.zeros(4, 3), 6))
    with pytest.raises(ValueError, match=r"must be \(6,\)"):
        task.set_storey_heights(torch.zeros(5))
    task.set_translation_stats(torch.zeros(3), torch.ones(3))
    task.set_storey_heights(torch.zeros(STOREYS))
    bad = _frames(4, 0)
    bad.items["floor"][1] = 7
    batch = {"latent": bad.latents, **bad.items}
    with pytest.raises(ValueError, match="floor label 7 is outside the head's 6 storeys"):
        task.compute_loss(batch, "val")
    with pytest.raises(ValueError, match="needs the storeys' heights"):
        _fit_without_heights(quiet_trainer)


def _fit_without_heights(trainer):
    task = _task(1.0)
    task.set_translation_stats(torch.zeros(3), torch.ones(3))
    loader = torch.utils.data.DataLoader(_frames(8, 0), batch_size=4)
    trainer(max_epochs=1).fit(task, loader)


def test_posenet_builds_the_storey_head():
    task = PoseNetTask(hidden=16, storeys=4)
    assert task.storeys == 4 and task.head.out.out_features == 10
    assert PoseNetTask(hidden=16).storeys == 0  # the paper's PoseNet by default
