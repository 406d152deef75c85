"""Places across car-park runs: training pairs and a database / query split.

Sequences are ``"<run>/<camera>"`` folders of ``blindkit data carpark`` output (read with
:class:`blindkit.downstream.PoseFrames`). Training pairs each frame of one run with the
nearest frame of *another* run on the same floor (at most ``pair_radius`` metres away): the
same place, with the parked cars changed. Evaluation retrieves each query frame (another
run, another day) among the database frames of a reference run.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import lightning.pytorch as pl
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset

from blindkit.downstream import PoseFrames
from blindkit.registry import register

__all__ = ["PlaceDataModule", "PlacePairs", "PlaceQueries", "SequenceFrames"]


class SequenceFrames:
    """The frames of one sequence: images, or latents once :meth:`cache` has run."""

    def __init__(self, frames: PoseFrames) -> None:
        self.frames = frames
        self.translation: Tensor = frames.poses["translation"]
        self.floor: Tensor = frames.poses["floor"]
        self.latents: Tensor | None = None

    def __len__(self) -> int:
        return len(self.frames)

    def item(self, i: int) -> Tensor:
        """Frame ``i``'s latent (if cached) or image."""
        return self.latents[i] if self.latents is not None else self.frames[i]["image"]

    @property
    def key(self) -> str:
        """``"latent"`` once cached, else ``"image"``."""
        return "latent" if self.latents is not None else "image"

    @torch.no_grad()
    def cache(self, encode: Callable[[Tensor], Tensor], batch_size: int = 64) -> None:
        """Replace the images by ``encode``'s latents (kept as float16)."""
        if self.latents is not None:
            return
        out = []
        for s in range(0, len(self.frames), batch_size):
            images = torch.stack(
                [self.frames[i]["image"] for i in range(s, min(s + batch_size, len(self)))]
            )
            out.append(encode(images).half().cpu())
        self.latents = torch.cat(out)


class PlacePairs(Dataset[dict[str, Any]]):
    """Anchor / positive pairs of the same place in two different sequences.

    Args:
        sequences: at least two sequences.
        radius: the largest distance (metres) between an anchor and its positive.

    Raises:
        ValueError: fewer than two sequences, or no frame has a partner within ``radius``.
    """

    def __init__(self, sequences: list[SequenceFrames], radius: float) -> None:
        if len(sequences) < 2:
            raise ValueError(
                "place pairs need at least two training sequences (runs) to pair across"
            )
        self.sequences = sequences
        self.pairs: list[tuple[int, int, int, int]] = []
        for a, sa in enumerate(sequences):
            for b, sb in enumerate(sequences):
                if a == b:
                    continue
                dist = torch.cdist(sa.translation.double(), sb.translation.double())
                dist[sa.floor.view(-1, 1) != sb.floor.view(1, -1)] = float("inf")
                best, j = dist.min(1)
                self.pairs += [(a, i, b, int(j[i])) for i in range(len(sa)) if best[i] <= radius]
        if not self.pairs:
            raise ValueError(
                f"no frame has a frame of another sequence within {radius} m on its floor; "
                "raise pair_radius or render the runs with a smaller --spacing"
            )

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, index: int) -> dict[str, Any]:
        a, i, b, j = self.pairs[index]
        sa, sb = self.sequences[a], self.sequences[b]
        return {
            sa.key: sa.item(i),
            f"positive_{sb.key}": sb.item(j),
            "translation": sa.translation[i],
            "floor": sa.floor[i],
        }


class PlaceQueries(Dataset[dict[str, Any]]):
    """The database frames (``role`` 0) followed by the query frames (``role`` 1)."""

    def __init__(self, database: SequenceFrames, queries: list[SequenceFrames]) -> None:
        self.parts = [(database, 0)] + [(q, 1) for q in queries]
        self.index = [(p, i) for p, (seq, _) in enumerate(self.parts) for i in range(len(seq))]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, index: int) -> dict[str, Any]:
        p, i = self.index[index]
        seq, role = self.parts[p]
        return {
            seq.key: seq.item(i),
            "translation": seq.translation[i],
            "floor": seq.floor[i],
            "role": torch.tensor(role),
        }


@register("datamodule", "carpark-places")
class PlaceDataModule(pl.LightningDataModule):
    """Place-recognition data from car-park runs.

    Args:
        root: the data folder (``blindkit data carpark --out``).
        train: training sequences, ``"<run>/<camera>"``, at least two runs.
        database: the reference sequence of evaluation.
        queries: sequences whose frames are looked up in the database (other runs, so the
            cars have changed).
        floors: keep only these storeys (``None``: all).
        pair_radius: metres within which a frame of another run is a training positive.
        batch_size: pairs per training batch (the other pairs are the negatives).
        eval_batch_size: frames per evaluation batch (``None``: ``batch_size``).
        num_workers: DataLoader workers.
        in_memory: decode all images at setup.
    """

    def __init__(
        self,
        root: str,
        train: list[str],
        database: str,
        queries: list[str],
        floors: list[int] | None = None,
        pair_radius: float = 2.0,
        batch_size: int = 32,
        eval_batch_size: int | None = None,
        num_workers: int = 0,
        in_memory: bool = True,
    ) -> None:
        super().__init__()
        if len(train) < 2:
            raise ValueError(f"PlaceDataModule needs at least two training sequences, got {train}")
        if not queries:
            raise ValueError("PlaceDataModule needs at least one query sequence")
        self.root, self.train, self.database, self.queries = (
            root,
            list(train),
            database,
            list(queries),
        )
        self.floors, self.pair_radius = floors, pair_radius
        self.batch_size, self.eval_batch_size = batch_size, eval_batch_size or batch_size
        self.num_workers, self.in_memory = num_workers, in_memory
        self.train_set: PlacePairs | None = None
        self.eval_set: PlaceQueries | None = None
        self._sequences: dict[str, SequenceFrames] = {}

    def _seq(self, name: str) -> SequenceFrames:
        if name not in self._sequences:
            self._sequences[name] = SequenceFrames(
                PoseFrames(self.root, name, self.floors, self.in_memory)
            )
        return self._sequences[name]

    def setup(self, stage: str | None = None) -> None:
        if self.train_set is None:
            self.train_set = PlacePairs([self._seq(s) for s in self.train], self.pair_radius)
            self.eval_set = PlaceQueries(
                self._seq(self.database), [self._seq(q) for q in self.queries]
            )

    def cache_latents(self, encode: Callable[[Tensor], Tensor]) -> None:
        """Encode every frame once (a frozen encoder gives the same latent every epoch)."""
        self.setup()
        for seq in self._sequences.values():
            seq.cache(encode, self.eval_batch_size)

    def train_dataloader(self) -> DataLoader[dict[str, Any]]:
        self.setup()
        assert self.train_set is not None
        return DataLoader(
            self.train_set,
            batch_size=self.batch_size,
            shuffle=True,
            drop_last=len(self.train_set) > self.batch_size,
            num_workers=self.num_workers,
        )

    def val_dataloader(self) -> DataLoader[dict[str, Any]]:
        self.setup()
        assert self.eval_set is not None
        return DataLoader(
            self.eval_set, batch_size=self.eval_batch_size, num_workers=self.num_workers
        )

    def test_dataloader(self) -> DataLoader[dict[str, Any]]:
        return self.val_dataloader()
