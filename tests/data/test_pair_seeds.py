"""Every draw of a training pair is a function of (seed, epoch, index): not of the batch a
sample falls in, nor of torch's global RNG, so runs resume and DDP ranks split cleanly."""

import torch

from blindkit.data import BlindDataModule, ClassSet, ShapesSource
from blindkit.data.seeding import EpochSampler


def _dm(**kw) -> BlindDataModule:
    src = ShapesSource(16, 4, 8, 2, natural=True, size=32)
    dm = BlindDataModule([src], ClassSet(names=["shape"]), image_size=32, cutout_size=32,
                         batch_size=4, natural_ratio=0.5, held_out=src.held_out(), **kw)
    dm.setup("fit")
    return dm


def _train_batch(dm, index):
    items = [dm.train_set[i] for i in index]
    batch = {"image": torch.stack([it["image"] for it in items]), "index": torch.tensor(index)}
    return dm.compose(batch, train=True)[0]


def test_a_sample_overlay_does_not_depend_on_its_batch_or_the_global_rng():
    dm = _dm(augment=False)
    torch.manual_seed(1)
    whole = _train_batch(dm, [16, 17, 18, 19])  # epoch 1, items 0-3
    torch.manual_seed(2)
    halves = [_train_batch(dm, [16, 17]), _train_batch(dm, [18, 19])]
    # the masks exactly; the colours to float noise (objects are warped in groups by box size)
    assert torch.equal(whole["overlay_mask"], torch.cat([h["overlay_mask"] for h in halves]))
    assert torch.allclose(whole["overlay"], torch.cat([h["overlay"] for h in halves]), atol=1e-5)
    # ...and the next epoch draws new overlays on the same backgrounds
    later = _train_batch(dm, [32, 33, 34, 35])
    assert torch.equal(later["image"], whole["image"])
    assert not torch.equal(later["overlay"], whole["overlay"])


def test_augmentation_is_seeded_by_the_batch_and_leaves_the_global_rng_alone():
    dm = _dm()
    torch.manual_seed(3)
    state = torch.get_rng_state()
    a = _train_batch(dm, [4, 5, 6, 7])
    assert torch.equal(torch.get_rng_state(), state)
    torch.manual_seed(4)
    b = _train_batch(dm, [4, 5, 6, 7])
    assert torch.equal(a["image"], b["image"]) and torch.equal(a["overlay"], b["overlay"])


def test_the_sampler_encodes_the_epoch_and_skips_once_when_resumed():
    s = EpochSampler(6, seed=0)
    s.set_epoch(2)
    first = list(s)
    assert sorted(first) == list(range(12, 18))
    s.skip = 4
    assert list(s) == first[4:] and list(s) == first  # the skip applies once


def test_per_sample_draws_follow_the_overlay_distribution_of_one_batch_draw():
    """Seeding each sample apart must not change what is drawn (the main job's regression hunt,
    docs/quickstart.md#over-seeds): counts, scales, angles, flips and bank picks over many
    samples match those of the overlay's own batch draw, and no two samples repeat a draw."""
    from blindkit.data.overlay import Overlay
    from blindkit.data.seeding import per_sample_params

    ov = Overlay(k_min=1, k_max=3, scale=(0.2, 0.6), rotation=10, translate=0.8)
    n, bank, size = 2048, 50, (64, 64)
    batch = ov.sample(n, bank, size, torch.Generator().manual_seed(0))
    each = per_sample_params(ov, list(range(n)), seed=123, n_bank=bank, size=size)

    def stats(p):
        v = p.index >= 0
        return torch.tensor([
            v.sum(1).float().mean(), p.scale[v].float().mean(), p.angle[v].float().std(),
            p.flip[v].float().mean(), p.index[v].float().mean() / bank,
        ])

    # tolerances: a few standard errors at n = 2048 (the counts' sd is 0.8, scale's 0.12, ...)
    assert torch.allclose(stats(each), stats(batch), atol=0.05, rtol=0.05), (stats(each), stats(batch))
    rows = {tuple(r) for r in torch.cat([each.scale, each.angle], 1).tolist()}
    assert len(rows) == n
