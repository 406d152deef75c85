"""Pose tasks learn on tiny renders; frozen encoders stay frozen; checkpoints and weights load."""

from __future__ import annotations

import lightning.pytorch as pl
import pytest
import torch
from torch import nn

from blindkit.checkpoint import CheckpointError, load_vqvae
from blindkit.downstream import (
    DownstreamTask,
    LatentFrames,
    PoseDataModule,
    PoseFrames,
    PoseHead,
    PoseNetTask,
    PoseRegressionTask,
    ResidualPoseHead,
    ResNetBackbone,
    pose_errors,
)
from blindkit.models import VQVAE2, LatentEncoder
from blindkit.registry import REGISTRY, get, register
from blindkit.tasks import VQVAETask


def _trainer(epochs):
    return pl.Trainer(
        max_epochs=epochs,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
    )


@torch.no_grad()
def _median_error(task, loader):
    task.eval()
    out = [(*task.predict_pose(b), b["translation"], b["quaternion"]) for b in loader]
    pt, pq, tt, tq = (torch.cat(x) for x in zip(*out, strict=False))
    return pose_errors(pt, pq, tt, tq).summary()["median_t"]


@pytest.fixture
def vq_checkpoint(tmp_path, tiny_data, tiny_net_kwargs):
    """A real VQVAETask checkpoint: a few steps on the frames (data-initialised codebooks)."""
    pl.seed_everything(0, verbose=False)
    task = VQVAETask(net=VQVAE2(**tiny_net_kwargs), grid_size=0)
    frames = PoseFrames(tiny_data, "D1T1/centre")
    loader = torch.utils.data.DataLoader(frames, batch_size=16, shuffle=True)
    trainer = pl.Trainer(
        max_steps=8,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
    )
    trainer.fit(task, loader)
    path = tmp_path / "vq.ckpt"
    trainer.save_checkpoint(path)
    return path


@pytest.mark.parametrize("kind", ["conv", "residual"])
def test_head_on_frozen_encoder_learns(tiny_data, kind):
    pl.seed_everything(0, verbose=False)
    dm = PoseDataModule(str(tiny_data), train=["D1T1/centre"], batch_size=16)
    encoder = nn.Sequential(nn.Conv2d(3, 32, 4, 4), nn.BatchNorm2d(32), nn.ReLU())
    head: nn.Module = (
        PoseHead(32, channels=32, hidden=64, dropout=0.0)
        if kind == "conv"
        else ResidualPoseHead(32, widths=(16, 32), blocks=1, hidden=64, dropout=0.0)
    )
    task = PoseRegressionTask(encoder, head, lr=2e-3, cache_latents=True)
    before_params = {k: v.clone() for k, v in task.encoder.state_dict().items()}
    dm.setup()
    task.set_translation_stats(*dm.pose_statistics())
    before = _median_error(task, dm.train_dataloader())
    _trainer(25).fit(task, dm)
    assert isinstance(dm.train_set, LatentFrames)  # latents were cached once
    after = _median_error(task, dm.train_dataloader())
    assert after < 0.4 * before, (before, after)
    # Frozen: no gradients, eval mode (even after fit put the task in train mode), and its
    # BatchNorm statistics did not move.
    assert not any(p.requires_grad for p in task.encoder.parameters())
    task.train()
    assert not task.encoder.training and task.head.training
    for k, v in task.encoder.state_dict().items():
        assert torch.equal(v, before_params[k]), k


def test_encoder_from_checkpoint_path(vq_checkpoint, tiny_data):
    task = PoseRegressionTask(str(vq_checkpoint))
    assert isinstance(task.encoder, LatentEncoder)
    assert not task.encoder.training and not any(p.requires_grad for p in task.encoder.parameters())
    x = torch.stack([PoseFrames(tiny_data, "D1T1/centre")[i]["image"] for i in range(4)])
    ref = load_vqvae(vq_checkpoint).latent(x)
    assert torch.equal(task.encode(x), ref)
    assert task.head.features[0].in_channels == ref.shape[1]  # head built for the latent
    with pytest.raises(CheckpointError, match="does not exist"):
        PoseRegressionTask(str(vq_checkpoint) + ".missing")


def test_posenet_trains_end_to_end_and_reloads_weights(tiny_data, tmp_path):
    pl.seed_everything(0, verbose=False)
    dm = PoseDataModule(str(tiny_data), train=["D1T1/centre"], batch_size=16)
    task = PoseNetTask(
        ResNetBackbone(widths=(8, 16, 16, 32), blocks=(1, 1, 1, 1)), hidden=64, dropout=0.0, lr=3e-3
    )
    assert all(p.requires_grad for p in task.encoder.parameters())  # trained end to end
    dm.setup()
    task.set_translation_stats(*dm.pose_statistics())
    before = _median_error(task, dm.train_dataloader())
    _trainer(40).fit(task, dm)
    after = _median_error(task, dm.train_dataloader())
    assert after < 0.6 * before, (before, after)
    weights = tmp_path / "backbone.pt"
    torch.save(task.encoder.state_dict(), weights)
    again = PoseNetTask(
        ResNetBackbone(widths=(8, 16, 16, 32), blocks=(1, 1, 1, 1)), weights=str(weights)
    )
    for k, v in task.encoder.state_dict().items():
        assert torch.equal(again.encoder.state_dict()[k], v)
    with pytest.raises(CheckpointError, match="do not fit"):
        PoseNetTask(ResNetBackbone(widths=(8, 8, 8, 8), blocks=(1, 1, 1, 1)), weights=str(weights))
    with pytest.raises(CheckpointError, match="does not exist"):
        PoseNetTask(weights=str(tmp_path / "missing.pt"))


def test_missing_statistics_is_a_clear_error(tiny_data):
    dm = PoseDataModule(str(tiny_data), train=["D1T1/centre"], batch_size=16)
    dm.setup()
    task = PoseRegressionTask(nn.Conv2d(3, 4, 4, 4), PoseHead(4, channels=4, hidden=8))
    loader = dm.train_dataloader()
    with pytest.raises(ValueError, match="translation statistics"):
        _trainer(1).fit(task, loader)


def test_registered_and_extensible(tiny_data):
    assert get("downstream_task", "pose-regression") is PoseRegressionTask
    assert get("downstream_task", "posenet") is PoseNetTask
    assert get("datamodule", "carpark-poses") is PoseDataModule

    @register("downstream_task", "test-floor-classifier")
    class FloorTask(DownstreamTask):
        def compute_loss(self, batch, stage):
            logits = self.head(self.latent(batch))
            loss = nn.functional.cross_entropy(logits, batch["floor"])
            self.log(f"{stage}/loss", loss, batch_size=len(logits))
            return loss

    try:
        enc = nn.Sequential(nn.Conv2d(3, 8, 3, 2, 1), nn.ReLU())
        head = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(8, 2))
        task = FloorTask(enc, head, optimizer=lambda p: torch.optim.Adam(p, 1e-2))
        dm = PoseDataModule(str(tiny_data), train=["D1T1/centre"], batch_size=16)
        _trainer(2).fit(task, dm)
        assert not any(p.requires_grad for p in task.encoder.parameters())
        assert get("downstream_task", "test-floor-classifier") is FloorTask
    finally:
        REGISTRY.unregister("downstream_task", "test-floor-classifier")


def test_residual_head_outputs_storeys_and_refuses_no_blocks():
    head = ResidualPoseHead(8, widths=(8, 16), blocks=1, hidden=16, storeys=4)
    t, logq, logits = head(torch.rand(3, 8, 8, 8))
    assert t.shape == logq.shape == (3, 3) and logits.shape == (3, 4) and head.storeys == 4
    (t.sum() + logits.sum()).backward()
    assert all(p.grad is not None for p in head.trunk.parameters())  # the stages train
    with pytest.raises(ValueError, match="blocks must be >= 1"):
        ResidualPoseHead(8, blocks=0)
