import torch

from blindkit.losses import (
    masked_mse,
    masked_reconstruction_loss,
    siamese_latent_loss,
    siamese_reconstruction_loss,
    total_loss,
)


def _pair():
    torch.manual_seed(0)
    x = torch.rand(2, 3, 16, 16)
    recon = torch.rand(2, 3, 16, 16, requires_grad=True)
    mask = torch.zeros(2, 1, 16, 16)
    mask[:, :, 4:10, 3:9] = 1.0
    return x, recon, mask


def test_masked_reconstruction_sends_no_gradient_inside_mask():
    x, recon, mask = _pair()
    masked_reconstruction_loss(x, recon, mask).backward()
    inside = mask.expand_as(recon).bool()
    assert torch.all(recon.grad[inside] == 0)
    assert torch.all(recon.grad[~inside] != 0)


def test_siamese_reconstruction_sends_no_gradient_outside_mask():
    x, recon, mask = _pair()
    siamese_reconstruction_loss(x, recon, mask).backward()
    inside = mask.expand_as(recon).bool()
    assert torch.all(recon.grad[~inside] == 0)
    assert torch.all(recon.grad[inside] != 0)


def test_area_normalisation_does_not_drift_with_object_size():
    x = torch.zeros(1, 3, 32, 32)
    recon = torch.full_like(x, 0.5)
    small = torch.zeros(1, 1, 32, 32)
    small[..., :2, :2] = 1
    big = torch.zeros(1, 1, 32, 32)
    big[..., :20, :20] = 1
    assert torch.isclose(siamese_reconstruction_loss(x, recon, small), torch.tensor(0.25))
    assert torch.isclose(siamese_reconstruction_loss(x, recon, big), torch.tensor(0.25))
    # An empty mask: no pixel counts, a zero loss rather than NaN.
    assert masked_mse(x, recon, torch.zeros(1, 1, 32, 32)).item() == 0.0


def test_soft_mask_weights_pixels():
    x = torch.zeros(1, 1, 1, 2)
    recon = torch.tensor([[[[1.0, 2.0]]]])
    w = torch.tensor([[[[1.0, 0.5]]]])
    assert torch.isclose(masked_mse(x, recon, w), torch.tensor((1.0 + 0.5 * 4.0) / 1.5))


def test_latent_loss_is_mean_l1_and_total_combines():
    a, b = torch.zeros(2, 4, 3, 3), torch.full((2, 4, 3, 3), 2.0)
    assert siamese_latent_loss(a, b).item() == 2.0
    assert total_loss(torch.tensor(1.0), torch.tensor(2.0), 0.5).item() == 2.0
