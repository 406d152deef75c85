"""Make a fixed evaluation overlay set from a datamodule's held-out split.

:func:`make_overlay_set` is the code behind ``blindkit data overlay-set``
(:mod:`blindkit.cli.data_overlay_set`). Only held-out images (backgrounds and cut-outs) enter
the set, and each sample holds exactly one pasted object, so per-class figures are well
defined. Classes alternate over the samples. The set is read back with
:class:`~blindkit.data.overlay_set.OverlaySet`.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from blindkit.data.cutouts import CutoutBank, progress_bar
from blindkit.data.datamodule import BlindDataModule
from blindkit.data.datasets import fit_size
from blindkit.data.errors import EmptySplitError
from blindkit.data.overlay import OverlayOutput
from blindkit.data.overlay_set import check_overlay_set_out, write_overlay_set

__all__ = ["make_overlay_set"]


def _samples(
    dm: BlindDataModule, n: int, seed: int, progress: bool, chunk: int = 32
) -> tuple[list[str], Iterator[dict[str, Any]]]:
    dm.scan()
    split = dm.val_split
    backgrounds = dm.verify(split.backgrounds, False, "held-out backgrounds")
    if not backgrounds:
        raise EmptySplitError(
            f"the held-out split ({dm.held_out!r}) has no background without "
            f"{dm.class_set.name!r}; raise the held-out fraction"
        )
    if not split.objects:
        raise EmptySplitError(
            f"the held-out split ({dm.held_out!r}) has no cut-out of {dm.class_set.name!r}; "
            "raise the held-out fraction"
        )
    bank = CutoutBank.build(split.objects, dm.cutout_size, dm.bad, dm.max_cutouts, seed, progress)
    classes = sorted(set(bank.class_names))
    missing = sorted({o.class_name for _, o in dm.train_split.objects} - set(classes))
    if missing:
        warnings.warn(
            f"no held-out cut-out of {', '.join(missing)}: the set holds only "
            f"{', '.join(classes)} (raise the held-out fraction to include them)",
            stacklevel=3,
        )
    overlay = dm.overlay.with_objects(1, 1)  # one pasted object per sample
    g = torch.Generator().manual_seed(seed)
    order = torch.randperm(len(backgrounds), generator=g).tolist()
    plan = [(i, classes[i % len(classes)], order[i % len(order)]) for i in range(n)]

    def load(item: tuple[Any, Any]) -> Tensor:
        src, ref = item
        return fit_size(src.load_image(ref), dm.size, dm.resize, pad_value=dm.pad_value)

    members = {
        c: torch.tensor([k for k, name in enumerate(bank.class_names) if name == c])
        for c in classes
    }

    def sample(j: int, i: int, cname: str, x: Tensor, out: OverlayOutput) -> dict[str, Any]:
        src, ref = backgrounds[plan[i][2]]
        objs = []
        for rec in out.params.record(j):
            k = int(members[cname][int(str(rec.pop("bank_index")))])
            objs.append({**bank.records[k], **rec})
        return {
            "image": x[j],
            "overlay": out.overlay[j],
            "overlay_mask": out.mask[j],
            "class_name": cname,
            "record": {
                "source": src.name,
                "image": ref.key,
                "image_id": ref.image_id,
                "objects": objs,
            },
        }

    def generate() -> Iterator[dict[str, Any]]:
        bar = progress_bar(n, "overlay set", progress)
        for start in range(0, n, chunk):  # in plan order, one overlay call per class and chunk
            done: dict[int, dict[str, Any]] = {}
            for cname in classes:
                part = [p for p in plan[start : start + chunk] if p[1] == cname]
                if not part:
                    continue
                x = torch.stack([load(backgrounds[b]) for _, _, b in part])
                m = members[cname]
                out = overlay(x, bank.rgb[m], bank.mask[m], generator=g)
                for j, (i, _, _) in enumerate(part):
                    done[i] = sample(j, i, cname, x, out)
            for i in sorted(done):
                yield done[i]
                if bar is not None:
                    bar.update(1)
        if bar is not None:
            bar.close()

    return classes, generate()


def make_overlay_set(
    dm: BlindDataModule,
    out: str | Path,
    n: int = 200,
    seed: int = 0,
    overwrite: bool = False,
    progress: bool = False,
) -> Path:
    """Write ``n`` held-out samples of ``dm``'s pipeline as a fixed evaluation set.

    Args:
        dm: the (not necessarily set-up) datamodule whose sources, class set, held-out split,
            image size and overlay parameters are used; the overlay pastes one object each.
        out: the folder to write.
        n: number of samples.
        seed: seed of the background order and the overlays.
        overwrite: replace an existing set.
        progress: show progress bars.

    Returns:
        The folder (read it with :class:`~blindkit.data.overlay_set.OverlaySet`).

    Raises:
        EmptySplitError: the held-out split has no backgrounds or no cut-outs.
        OverlaySetError: ``out`` holds a set and ``overwrite`` is false (checked first).
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    check_overlay_set_out(out, overwrite)
    classes, samples = _samples(dm, n, seed, progress)
    meta = {
        "classes": classes,
        "class_set": dm.class_set.name,
        "n": n,
        "held_out": {
            "fraction": dm.held_out.fraction,
            "seed": dm.held_out.seed,
            "keys_file": dm.held_out.keys_file,
        },
        "sources": [repr(s) for s in dm.sources],
        "overlay": repr(dm.overlay),
        "image_size": list(dm.size),
        "resize": dm.resize,
    }
    root = write_overlay_set(out, samples, meta, seed=seed, overwrite=overwrite)
    dm.bad.warn("blindkit data overlay-set")
    return root
