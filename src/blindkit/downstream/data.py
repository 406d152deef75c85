"""Posed frames from ``blindkit data carpark`` output (or any folder in its format).

A *sequence* is ``"<run>/<camera>"`` under the data root, e.g. ``"D1T2/centre"``: a folder
with ``poses.csv`` (``frame,floor,x,y,z,qw,qx,qy,qz``) and ``images/<frame:06d>.png``.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from torch import Tensor
from torch.utils.data import ConcatDataset, DataLoader, Dataset

from blindkit.data.errors import DataError
from blindkit.data.io import read_image
from blindkit.registry import register

__all__ = [
    "LatentFrames",
    "PoseDataError",
    "PoseDataModule",
    "PoseFrames",
    "encode_dataset",
    "read_poses",
    "storey_heights",
]

HEADER = ["frame", "floor", "x", "y", "z", "qw", "qx", "qy", "qz"]


class PoseDataError(DataError):
    """A pose sequence folder or its ``poses.csv`` is missing or malformed (names the file)."""


def read_poses(path: str | Path) -> dict[str, Tensor]:
    """Read a ``poses.csv``.

    Returns:
        ``frame`` and ``floor`` ``(N,)`` long, ``translation`` ``(N, 3)``, ``quaternion``
        ``(N, 4)``.

    Raises:
        PoseDataError: the file is missing, has another header, or a row does not parse.
    """
    p = Path(path)
    if not p.is_file():
        raise PoseDataError(
            f"{p}: not found; write the data with `blindkit data carpark --out ...`"
        )
    with p.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or [c.strip() for c in rows[0]] != HEADER:
        raise PoseDataError(
            f"{p}: header must be {','.join(HEADER)}, got {','.join(rows[0]) if rows else '(empty)'}"
        )
    frames, floors, vals = [], [], []
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != len(HEADER):
            raise PoseDataError(f"{p}: line {n} has {len(row)} fields, expected {len(HEADER)}")
        try:
            frames.append(int(row[0]))
            floors.append(int(row[1]))
            vals.append([float(v) for v in row[2:]])
        except ValueError:
            raise PoseDataError(f"{p}: line {n} does not parse: {','.join(row)}") from None
    if not frames:
        raise PoseDataError(f"{p}: no poses")
    v = torch.tensor(vals, dtype=torch.float32)
    return {
        "frame": torch.tensor(frames),
        "floor": torch.tensor(floors),
        "translation": v[:, :3],
        "quaternion": v[:, 3:],
    }


def storey_heights(floor: Tensor, translation: Tensor, storeys: int) -> Tensor:
    """Mean height (``translation[:, 2]``) of the frames on each storey ``0..storeys-1``.

    Returns:
        ``(storeys,)``; NaN for a storey without frames.

    Example:
        >>> storey_heights(torch.tensor([0, 0, 2]), torch.tensor([[0, 0, 1.0], [0, 0, 2.0], [0, 0, 7.0]]), 3)
        tensor([1.5000,    nan, 7.0000])
    """
    z = translation[:, 2].float()
    out = torch.full((storeys,), float("nan"))
    for k in range(storeys):
        sel = floor == k
        if sel.any():
            out[k] = z[sel].mean()
    return out


class PoseFrames(Dataset[dict[str, Any]]):
    """The frames of one sequence, optionally only some floors.

    Args:
        root: the data folder.
        sequence: ``"<run>/<camera>"``.
        floors: keep the frames on these storeys (``None``: all).
        in_memory: decode every image once at construction.

    Raises:
        PoseDataError: the sequence is missing, empty after filtering, or an image is missing.
    """

    def __init__(
        self,
        root: str | Path,
        sequence: str,
        floors: Sequence[int] | None = None,
        in_memory: bool = True,
    ) -> None:
        self.folder = Path(root) / sequence
        if not self.folder.is_dir():
            raise PoseDataError(
                f"{self.folder}: no such sequence folder (sequences are '<run>/<camera>')"
            )
        poses = read_poses(self.folder / "poses.csv")
        keep = torch.ones(len(poses["frame"]), dtype=torch.bool)
        if floors is not None:
            keep = torch.isin(poses["floor"], torch.tensor(list(floors)))
            if not keep.any():
                have = sorted(set(poses["floor"].tolist()))
                raise PoseDataError(
                    f"{self.folder}: no frames on floors {list(floors)}; it has floors {have}"
                )
        self.poses = {k: v[keep] for k, v in poses.items()}
        self.sequence = sequence
        self.files = [self.folder / "images" / f"{int(f):06d}.png" for f in self.poses["frame"]]
        for f in self.files:
            if not f.is_file():
                raise PoseDataError(f"{f}: image listed in {self.folder / 'poses.csv'} is missing")
        self.images: list[Tensor] | None = (
            [read_image(f) for f in self.files] if in_memory else None
        )

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, i: int) -> dict[str, Any]:
        img = self.images[i] if self.images is not None else read_image(self.files[i])
        return {
            "image": img,
            "translation": self.poses["translation"][i],
            "quaternion": self.poses["quaternion"][i],
            "floor": self.poses["floor"][i],
            "frame": self.poses["frame"][i],
        }


class LatentFrames(Dataset[dict[str, Any]]):
    """A dataset whose images were replaced by precomputed latents (kept as float16)."""

    def __init__(self, latents: Tensor, items: dict[str, Tensor]) -> None:
        self.latents, self.items = latents, items

    def __len__(self) -> int:
        return len(self.latents)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return {"latent": self.latents[i], **{k: v[i] for k, v in self.items.items()}}


@torch.no_grad()
def encode_dataset(
    dataset: Dataset[dict[str, Any]], encode: Callable[[Tensor], Tensor], batch_size: int = 64
) -> LatentFrames:
    """Run ``encode`` over ``dataset``'s images once; return a :class:`LatentFrames`."""
    latents: list[Tensor] = []
    items: dict[str, list[Tensor]] = {}
    for batch in DataLoader(dataset, batch_size=batch_size):
        latents.append(encode(batch.pop("image")).half().cpu())
        for k, v in batch.items():
            items.setdefault(k, []).append(v)
    return LatentFrames(torch.cat(latents), {k: torch.cat(v) for k, v in items.items()})


def _sequences(
    root: str, seqs: Sequence[str], floors: Sequence[int] | None, in_memory: bool
) -> Dataset[dict[str, Any]]:
    parts = [PoseFrames(root, s, floors, in_memory) for s in seqs]
    return parts[0] if len(parts) == 1 else ConcatDataset(parts)


@register("datamodule", "carpark-poses")
class PoseDataModule(pl.LightningDataModule):
    """Train / validation / test sequences of posed frames.

    Args:
        root: the data folder (``blindkit data carpark --out``).
        train: training sequences, ``"<run>/<camera>"``.
        val: validation sequences (``None``: none).
        test: test sequences (``None``: the validation ones).
        train_floors: keep only these storeys for training (the cross-floor experiment).
        eval_floors: keep only these storeys for validation and testing.
        batch_size: batch size.
        num_workers: DataLoader workers.
        in_memory: decode all images at setup.
    """

    def __init__(
        self,
        root: str,
        train: list[str],
        val: list[str] | None = None,
        test: list[str] | None = None,
        train_floors: list[int] | None = None,
        eval_floors: list[int] | None = None,
        batch_size: int = 32,
        num_workers: int = 0,
        in_memory: bool = True,
    ) -> None:
        super().__init__()
        if not train:
            raise ValueError("PoseDataModule needs at least one training sequence")
        self.root, self.train, self.val, self.test = (
            root,
            list(train),
            val,
            test if test is not None else val,
        )
        self.train_floors, self.eval_floors = train_floors, eval_floors
        self.batch_size, self.num_workers, self.in_memory = batch_size, num_workers, in_memory
        self.train_set: Dataset[dict[str, Any]] | None = None
        self.val_set: Dataset[dict[str, Any]] | None = None
        self.test_set: Dataset[dict[str, Any]] | None = None

    def setup(self, stage: str | None = None) -> None:
        if self.train_set is None:
            self.train_set = _sequences(self.root, self.train, self.train_floors, self.in_memory)
            if self.val:
                self.val_set = _sequences(self.root, self.val, self.eval_floors, self.in_memory)
            if self.test:
                self.test_set = _sequences(self.root, self.test, self.eval_floors, self.in_memory)

    def _train_poses(self, key: str) -> Tensor:
        self.setup()
        assert self.train_set is not None
        parts = (
            self.train_set.datasets
            if isinstance(self.train_set, ConcatDataset)
            else [self.train_set]
        )
        out = []
        for part in parts:
            if isinstance(part, PoseFrames):
                out.append(part.poses[key])
            elif isinstance(part, LatentFrames):
                out.append(part.items[key])
            else:
                raise PoseDataError(f"cannot read poses from {type(part).__name__}")
        return torch.cat(out)

    def pose_statistics(self) -> tuple[Tensor, Tensor]:
        """Mean and standard deviation ``(3,)`` of the training positions."""
        t = self._train_poses("translation")
        return t.mean(0), t.std(0)

    def storey_heights(self, storeys: int) -> Tensor:
        """Mean height of the training frames on each of ``storeys`` storeys (NaN: none)."""
        return storey_heights(self._train_poses("floor"), self._train_poses("translation"), storeys)

    def cache_latents(self, encode: Callable[[Tensor], Tensor]) -> None:
        """Replace every split's images by ``encode``'s latents (for a frozen encoder)."""
        self.setup()
        for name in ("train_set", "val_set", "test_set"):
            ds = getattr(self, name)
            if ds is not None and not isinstance(ds, LatentFrames):
                setattr(self, name, encode_dataset(ds, encode, self.batch_size))

    def _loader(
        self, ds: Dataset[dict[str, Any]] | None, shuffle: bool, what: str
    ) -> DataLoader[dict[str, Any]]:
        if ds is None:
            raise PoseDataError(f"no {what} sequences were given to PoseDataModule")
        return DataLoader(
            ds, batch_size=self.batch_size, shuffle=shuffle, num_workers=self.num_workers
        )

    def train_dataloader(self) -> DataLoader[dict[str, Any]]:
        return self._loader(self.train_set, True, "training")

    def val_dataloader(self) -> DataLoader[dict[str, Any]] | list[DataLoader[dict[str, Any]]]:
        # No validation sequences: an empty list, which Lightning reads as "no validation".
        return [] if self.val_set is None else self._loader(self.val_set, False, "validation")

    def test_dataloader(self) -> DataLoader[dict[str, Any]]:
        return self._loader(self.test_set, False, "test")

    def predict_dataloader(self) -> DataLoader[dict[str, Any]]:
        return self._loader(self.test_set, False, "test")
