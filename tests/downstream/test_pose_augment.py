"""Train-time augmentation of pose batches: applied in training only, never to cached latents."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from blindkit.downstream import PoseAugmentation, PoseHead, PoseNetTask, PoseRegressionTask


def _encoder() -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(nn.Conv2d(3, 4, 3, padding=1), nn.ReLU())


def test_augmentation_acts_in_training_and_not_in_evaluation() -> None:
    torch.manual_seed(1)
    batch = {"image": torch.rand(4, 3, 32, 32)}
    task = PoseRegressionTask(
        _encoder(), PoseHead(4, channels=4, hidden=8), augment=PoseAugmentation(p_affine=1.0)
    )
    task.train()
    torch.manual_seed(2)
    trained = task.latent(batch)
    task.eval()
    evaluated = task.latent(batch)
    assert torch.equal(evaluated, task.encode(batch["image"]))  # evaluation sees the image as is
    assert (trained - evaluated).abs().mean() > 1e-3  # training sees a warped image
    plain = PoseRegressionTask(_encoder(), PoseHead(4, channels=4, hidden=8)).train()
    assert torch.equal(plain.latent(batch), evaluated)  # no augment: nothing changes


def test_augmentation_keeps_images_in_range_and_shape() -> None:
    torch.manual_seed(3)
    x = torch.rand(6, 3, 32, 32)
    y = PoseAugmentation(p_affine=1.0, color=0.2, p_color=1.0)(x)
    assert y.shape == x.shape and float(y.min()) >= 0.0 and float(y.max()) <= 1.0
    assert not torch.equal(x, y)


def test_posenet_passes_the_augmentation_on() -> None:
    aug = PoseAugmentation()
    assert PoseNetTask(augment=aug).augment is aug


def test_augmentation_with_cached_latents_is_refused() -> None:
    with pytest.raises(ValueError, match="augment and cache_latents"):
        PoseRegressionTask(
            _encoder(),
            PoseHead(4, channels=4, hidden=8),
            cache_latents=True,
            augment=PoseAugmentation(),
        )


@pytest.mark.parametrize(
    ("kw", "msg"), [({"translate": 0.6}, "translate"), ({"scale": (1.1, 0.9)}, "scale")]
)
def test_bad_augmentation_arguments_are_named(kw, msg) -> None:
    with pytest.raises(ValueError, match=msg):
        PoseAugmentation(**kw)
