import pytest
import torch

from blindkit.models import VQVAE2, LatentEncoder


@pytest.mark.parametrize("size", [64, 128, 256])
def test_shapes_and_concatenated_latent(size, tiny_net_kwargs):
    net = VQVAE2(**tiny_net_kwargs).eval()
    x = torch.rand(2, 3, size, size)
    recon, enc = net(x)
    d = tiny_net_kwargs["embed_dim"]
    assert recon.shape == x.shape
    assert enc.quant_top.shape == (2, d, size // 8, size // 8)
    assert enc.quant_bottom.shape == (2, d, size // 4, size // 4)
    assert enc.indices_top.shape == (2, size // 8, size // 8)
    assert enc.indices_bottom.shape == (2, size // 4, size // 4)
    e = net.latent(x)
    assert e.shape == (2, 2 * d, size // 4, size // 4)
    # e = [nearest-upsampled top ; bottom]: its channels are codebook vectors.
    top_up = e[:, :d, ::2, ::2]
    assert torch.allclose(top_up, enc.quant_top)
    assert torch.allclose(e[:, d:], enc.quant_bottom)
    assert LatentEncoder(net)(x).shape == e.shape


def test_default_sizes_follow_vqvae2():
    net = VQVAE2()
    assert net.quantize_t.num_codes == 512 and net.quantize_b.num_codes == 512
    assert net.quantize_t.dim == 64 and net.latent_channels == 128
    assert net.enc_b.net[0].out_channels == 64  # 128 channels, half in the first conv


def test_decode_codes_matches_decode(tiny_net_kwargs):
    net = VQVAE2(**tiny_net_kwargs).eval()
    x = torch.rand(1, 3, 64, 64)
    recon, enc = net(x)
    again = net.decode_codes(enc.indices_top, enc.indices_bottom)
    assert torch.allclose(recon, again, atol=1e-5)


def test_bad_input_is_a_clear_error(tiny_net_kwargs):
    net = VQVAE2(**tiny_net_kwargs)
    with pytest.raises(ValueError, match="divisible by 8"):
        net(torch.rand(1, 3, 60, 64))
    with pytest.raises(ValueError, match=r"expects \(B, 3, H, W\)"):
        net(torch.rand(1, 1, 64, 64))


def test_single_channel_and_config_roundtrip(tiny_net_kwargs):
    net = VQVAE2(in_channels=1, **tiny_net_kwargs)
    assert net(torch.rand(2, 1, 32, 32))[0].shape == (2, 1, 32, 32)
    clone = VQVAE2(**net.config)
    clone.load_state_dict(net.state_dict())
