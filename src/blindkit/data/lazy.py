"""Lazy image verification: a bad image is met, and handled, when it is first read.

At full-COCO scale decoding every image once at setup costs more than an epoch's worth of
waiting, so :class:`~blindkit.data.BlindDataModule` reads nothing at setup (unless
``verify_images``) and wraps its datasets in :class:`CheckedDataset`. A sample that fails to
load follows ``on_bad_sample``: ``raise`` raises its error (the same :class:`DataError`, naming
the file, as a setup-time check would), ``skip`` remembers it as bad, serves the next good
sample in its place and reports it. Reports travel with the batch (``bad_samples``, added by
:class:`ReportingCollate` in the DataLoader worker) to the main process, where the datamodule
counts each bad sample once and warns.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from torch.utils.data import Dataset

from blindkit.data.errors import DataError, EmptySplitError
from blindkit.data.source import OnBadSample

__all__ = ["BAD_SAMPLES", "CheckedDataset", "ReportingCollate"]

#: Batch key of the bad-sample reports: a list of ``(dataset name, index, message)``.
BAD_SAMPLES = "bad_samples"


class CheckedDataset(Dataset[dict[str, Any]]):
    """A dataset whose failing samples follow the bad-sample policy when read.

    Args:
        dataset: the wrapped map-style dataset (items are dicts).
        policy: ``raise`` or ``skip``.
        name: a label for reports (``train``, ``val``, ``train-natural``...).
    """

    def __init__(self, dataset: Any, policy: OnBadSample, name: str) -> None:
        self.dataset, self.policy, self.name = dataset, policy, name
        self.bad: set[int] = set()  # indices known to fail (in this process)
        self.pending: list[tuple[str, int, str]] = []  # reports not yet sent

    def __len__(self) -> int:
        return len(self.dataset)

    @property
    def items(self) -> Any:
        """The wrapped dataset's ``(source, ref)`` items."""
        return self.dataset.items

    def __getitem__(self, index: int) -> dict[str, Any]:
        """Item ``index % len`` (samplers may encode the epoch as ``epoch * len + i``).

        The item's ``index`` keeps the index asked for, the replacement of a skipped bad sample
        included, so the draws seeded by it do not depend on which samples were bad.
        """
        n = len(self.dataset)
        i = index % n if n else index
        for _ in range(n):
            if i not in self.bad:
                try:
                    item: dict[str, Any] = self.dataset[i]
                except DataError as exc:
                    if self.policy == "raise":
                        raise
                    self.bad.add(i)
                    self.pending.append((self.name, i, str(exc)))
                else:
                    if "index" in item:
                        item["index"] = index
                    return item
            i = (i + 1) % n
        raise EmptySplitError(
            f"every one of the {n} {self.name} samples failed to load (on_bad_sample='skip')"
        )

    def drain(self) -> list[tuple[str, int, str]]:
        """The reports gathered since the last call."""
        out, self.pending = self.pending, []
        return out


class ReportingCollate:
    """Collate with ``collate``, then add the reports of ``datasets`` under :data:`BAD_SAMPLES`.

    Args:
        collate: the inner collate function.
        datasets: the checked datasets this loader reads (backgrounds and naturals).
    """

    def __init__(
        self, collate: Callable[[list[Any]], Any], datasets: Mapping[str, CheckedDataset]
    ) -> None:
        self.collate, self.datasets = collate, dict(datasets)

    def __call__(self, samples: list[Any]) -> Any:
        batch = self.collate(samples)
        reports = [r for ds in self.datasets.values() for r in ds.drain()]
        if reports and isinstance(batch, dict):
            batch[BAD_SAMPLES] = reports
        return batch
