"""Pairs as a pure function of ``(seed, epoch, index)``: the order, the draws and the resume point.

:class:`~blindkit.data.BlindDataModule` makes every random choice of a training pair from
seeds derived here, never from a running random stream:

* the order of an epoch comes from :class:`EpochSampler` (seeded by ``(seed, epoch)``), which
  hands the datasets the index ``epoch * length + i``, so each sample knows its epoch;
* the overlay of each sample (which cut-outs, where, how warped) comes from a generator seeded
  by ``(seed, split, index)``, so it does not depend on the batch it falls in, on the number of
  processes (DDP), or on what ran before;
* the natural images of a batch and its augmentation come from ``(seed, first index)``.

A run stopped mid-epoch therefore resumes on exactly the pairs the uninterrupted run would
have seen: the datamodule saves only where the epoch stands (its ``state_dict``) and its
sampler skips the batches already trained on.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

import torch
from torch.utils.data import Sampler

from blindkit.data.overlay import Overlay, OverlayParams
from blindkit.files import key_bytes

__all__ = ["EpochSampler", "per_sample_params", "sample_seed", "torch_rng_seeded"]


def sample_seed(*parts: int | str) -> int:
    """A 63-bit seed mixed from ``parts`` (hashed: neighbouring inputs give unrelated seeds)."""
    text = key_bytes(":".join(str(p) for p in parts))
    return int.from_bytes(hashlib.blake2b(text, digest_size=8).digest(), "big") >> 1


def per_sample_params(
    overlay: Overlay, index: Sequence[int], seed: int, n_bank: int, size: tuple[int, int]
) -> OverlayParams:
    """The overlay parameters of a batch, each sample's drawn from its own ``(seed, index)``.

    Args:
        overlay: the compositing module (its ranges; its own generator is not used).
        index: each sample's index (``epoch * length + i`` in training).
        seed: the split's seed (see :func:`sample_seed`).
        n_bank: cut-outs in the bank.
        size: ``(H, W)`` of the backgrounds.
    """
    draws = [
        overlay.draw(1, n_bank, torch.Generator().manual_seed(sample_seed(seed, i))) for i in index
    ]
    u, k, picks = (torch.cat(parts) for parts in zip(*draws, strict=True))
    return overlay.params_from(u, k, picks, size)


@contextmanager
def torch_rng_seeded(seed: int | None, device: torch.device) -> Iterator[None]:
    """Run the block on torch's RNG seeded with ``seed``, restoring its state after.

    For code that draws from the global RNG (kornia's augmentations). Forks the CPU RNG and
    that of ``device`` when it is an accelerator; ``None`` runs the block on the RNG as is.
    """
    if seed is None:
        yield
        return
    on_cpu = device.type == "cpu"
    with torch.random.fork_rng(devices=[] if on_cpu else [device], device_type=device.type):
        torch.manual_seed(seed)
        yield


class EpochSampler(Sampler[int]):
    """Indices ``epoch * length + i`` in an order seeded by ``(seed, epoch)``.

    The datasets split the index back into epoch and item, so every epoch draws new overlays,
    and a resumed run sees exactly the order an uninterrupted one would, whatever the global
    RNG did meanwhile.

    Args:
        length: items per epoch.
        seed: base seed of the order.
        shuffle: shuffle within each epoch.
        epoch_source: where to read the epoch at each ``iter`` (the trainer's
            ``current_epoch``); without one, the last :meth:`set_epoch` value is used.
            Lightning's own ``set_epoch`` argument is off by one after a resume on an epoch
            boundary, so the datamodule passes the trainer's epoch instead.
    """

    def __init__(
        self,
        length: int,
        seed: int = 0,
        shuffle: bool = True,
        epoch_source: Callable[[], int] | None = None,
    ) -> None:
        self.length, self.seed, self.shuffle = length, seed, shuffle
        self.epoch_source = epoch_source
        self.epoch = 0
        self.skip = 0  # indices to skip once, when resuming mid-epoch

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch whose order and samples to yield (without ``epoch_source``)."""
        self.epoch = epoch

    def __len__(self) -> int:
        return self.length

    def __iter__(self) -> Iterator[int]:
        if self.epoch_source is not None:
            self.epoch = self.epoch_source()
        if self.shuffle:
            g = torch.Generator().manual_seed(self.seed * 7_919 + self.epoch)
            order = torch.randperm(self.length, generator=g)
        else:
            order = torch.arange(self.length)
        skip, self.skip = self.skip, 0
        yield from (self.epoch * self.length + order[skip:]).tolist()
