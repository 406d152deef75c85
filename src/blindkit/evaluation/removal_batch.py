"""Mask-free removal of image files in batches: :func:`remove_objects` and its loop.

Three stages overlap: DataLoader workers read each file and bring it to its processing size
(:func:`~blindkit.evaluation.removal.prepare`); the calling process groups images of one
processing size into batches, runs the network on them (channels-last on CPU and CUDA) and
brings each result back to its image's size (:func:`~blindkit.evaluation.removal.finish`) as
8-bit pixels; a thread pool encodes and writes the PNGs (OpenCV releases the GIL). Images
wait in per-size groups until a group is full; when more than :data:`BUFFER_BATCHES`
batches' worth wait (many sizes), the fullest group runs early, so memory stays bounded on
folders of mixed sizes.

At ``precision="32"`` the network is called one image at a time (the stages still overlap):
oneDNN and cuDNN choose kernels by batch size, and a batched float32 result differs from a
single one in the last bits, which moves 8-bit pixels and, rarely, a code. Per image, the
files are the same at any batch size, worker count and folder mix. Under ``"bf16"`` the
batches go through the network whole.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, cast

import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset

from blindkit.checkpoint import source_of
from blindkit.data.io import to_uint8
from blindkit.evaluation.removal import (
    PRECISIONS,
    OutputWriteError,
    RemovalError,
    finish,
    plan_outputs,
    prepare,
    read_image,
    run_network,
    write_uint8,
)
from blindkit.files import os_reason, shown
from blindkit.models.vqvae2 import VQVAE2

__all__ = ["BUFFER_BATCHES", "PreparedImages", "remove_objects", "run_batched"]

#: Images waiting for a batch, in batches: beyond this the fullest group runs early.
BUFFER_BATCHES = 4

#: ``(index, image at its processing size or None, (H, W) of the file, error or None)``.
Item = tuple[int, Tensor | None, tuple[int, int], str | None]


class PreparedImages(Dataset[Item]):
    """Image files read and brought to their processing size; errors returned, not raised.

    A worker that raised would have its exception re-raised with a worker traceback in the
    message; the error line travels back as data instead and the caller raises it.
    """

    def __init__(self, paths: Sequence[Path], size: int | None) -> None:
        self.paths, self.size = list(paths), size

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, index: int) -> Item:
        try:
            image = read_image(self.paths[index])
        except RemovalError as exc:
            return index, None, (0, 0), str(exc)
        h, w = image.shape[-2:]
        return index, prepare(image, self.size), (int(h), int(w)), None


def _as_is(item: Any) -> Any:
    return item


def _items(loader: DataLoader[Item]) -> Iterator[Item]:
    """The loader's items; a worker that died (killed, out of memory) is one RemovalError."""
    it = iter(loader)
    while True:
        try:
            item = next(it)
        except StopIteration:
            return
        except RuntimeError as exc:
            if not str(exc).startswith("DataLoader worker"):
                raise
            line = str(exc).strip().splitlines()[0]
            raise RemovalError(f"{line} (try fewer --workers, or 0)") from None
        yield item


def run_batched(
    net: VQVAE2,
    images: Sequence[Path],
    targets: Sequence[Path],
    size: int | None,
    batch_size: int,
    workers: int,
    precision: str,
    device: str | torch.device,
    progress: bool,
) -> None:
    """Decode ``images[i]`` through ``net`` and write it to ``targets[i]``, in batches.

    Args:
        net: the network, in eval mode on ``device``.
        images: the input files.
        targets: the output files, one per input.
        size: resolution policy (``None``: native).
        batch_size: images per network call.
        workers: DataLoader worker processes and writer threads (0: none; all inline).
        precision: ``"32"`` or ``"bf16"``.
        device: where the network runs.
        progress: show a progress bar on stderr.

    Raises:
        RemovalError: an input cannot be read or an output cannot be written.
    """
    from blindkit.progress import bar as progress_bar

    dev = torch.device(device)
    loader: DataLoader[Item] = DataLoader(
        PreparedImages(images, size),
        batch_size=None,
        shuffle=False,
        num_workers=workers,
        collate_fn=_as_is,
        pin_memory=dev.type == "cuda",
    )
    groups: dict[tuple[int, int], list[Item]] = {}
    waiting = 0
    pending: deque[Future[Path]] = deque()
    pool = ThreadPoolExecutor(max_workers=workers) if workers > 0 else None
    bar = progress_bar(total=len(images), desc="remove", unit="img", disable=not progress)

    def settle(keep: int) -> None:
        while len(pending) > keep:
            pending.popleft().result()  # re-raises a writer's RemovalError
            bar.update(1)

    def run(key: tuple[int, int]) -> None:
        nonlocal waiting
        items = groups.pop(key)
        waiting -= len(items)
        batch = torch.stack([x for _, x, _, _ in items if x is not None]).to(dev)
        if precision == "32":
            # One image per call (see the module doc): batched, 126 of 128 COCO files
            # differed from the one-at-a-time files in some pixels.
            recon = torch.cat([run_network(net, x[None], precision) for x in batch]).cpu()
        else:
            recon = run_network(net, batch, precision).cpu()
        for (index, _, hw, _), r in zip(items, recon, strict=True):
            # Here, not in the writers: torch ops in other threads would start more OpenMP
            # threads than there are cores. The writers only encode (releasing the GIL).
            pixels = to_uint8(finish(r, hw, size))
            if pool is None:
                write_uint8(targets[index], pixels)
                bar.update(1)
            else:
                pending.append(pool.submit(write_uint8, targets[index], pixels))
        settle(max(2 * batch_size, 4 * workers))  # writes in flight: the overlap

    try:
        for item in _items(loader):
            index, x, _, error = item
            if error is not None or x is None:
                raise RemovalError(error or f"cannot read input image {images[index]}")
            key = (int(x.shape[-2]), int(x.shape[-1]))
            groups.setdefault(key, []).append(item)
            waiting += 1
            if len(groups[key]) >= batch_size:
                run(key)
            elif waiting > BUFFER_BATCHES * batch_size:
                run(max(groups, key=lambda k: len(groups[k])))
        while groups:
            run(next(iter(groups)))
        settle(0)
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        bar.close()


def remove_objects(
    net: VQVAE2,
    inputs: Iterable[str | Path],
    out_dir: str | Path,
    size: int | None = None,
    device: str | torch.device = "cpu",
    progress: bool = True,
    overwrite: bool = False,
    batch_size: int = 8,
    workers: int = 2,
    precision: str = "32",
) -> list[Path]:
    """Decode every input image through ``net`` without a mask; write ``out_dir/<stem>.png``.

    Args:
        net: the blind network.
        inputs: image files and/or directories of images.
        out_dir: output directory (created).
        size: resolution policy, see the module doc.
        device: where to run the network.
        progress: show a progress bar on stderr.
        overwrite: replace outputs that already exist (refused otherwise, before any work).
        batch_size: images of one processing size grouped together; under ``"bf16"`` they go
            through the network in one call (in float32 one call per image, see
            :mod:`~blindkit.evaluation.removal_batch`).
        workers: DataLoader processes that decode and resize, and threads that write
            (0: all in this process, one image after the other).
        precision: ``"32"`` or ``"bf16"``.

    Returns:
        The written files, in input order. None is in ``out_dir`` before all are written.

    Raises:
        RemovalError: an unreadable input, clashing output names, an output that exists
            (without ``overwrite``) or would replace an input, or an unwritable output;
            ``out_dir`` is then as it was.
    """
    from blindkit.evaluation.staging import StagedFolder

    if batch_size < 1 or workers < 0:
        raise ValueError(f"batch_size must be >= 1 and workers >= 0, got {batch_size}, {workers}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    images, targets = plan_outputs(inputs, out_dir, overwrite)
    if net.in_channels != 3:  # every image is read as RGB (read_image)
        source = source_of(net)
        raise RemovalError(
            f"{shown(source) if source else 'the model'}: the network takes "
            f"{net.in_channels}-channel images; {shown(images[0])} holds 3-channel images "
            "(remove reads every image as RGB)"
        )
    net = net.to(device).eval()
    # Channels-last convolutions: measured 1.2-1.4x faster on CPU (oneDNN), fp32 and bf16.
    fast = torch.device(device).type in ("cpu", "cuda")
    if fast:
        cast(Any, net).to(memory_format=torch.channels_last)  # the stubs lack the keyword
    try:
        with StagedFolder(out_dir) as staged:
            tmp = [staged.path(t.name) for t in targets]
            run_batched(net, images, tmp, size, batch_size, workers, precision, device, progress)
    except OutputWriteError as exc:  # named at its final place, not in the staging folder
        final = Path(out_dir) / exc.path.name
        raise RemovalError(f"cannot write {shown(final)}: {exc.reason}") from exc
    except OSError as exc:  # the staging folder or the final rename
        raise RemovalError(f"cannot write into {shown(out_dir)}: {os_reason(exc)}") from exc
    finally:
        if fast:  # the caller's network as it was
            cast(Any, net).to(memory_format=torch.contiguous_format)
    return targets
