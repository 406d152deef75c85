"""Recall@k of place retrieval: is one of the k nearest database descriptors the same place?

A query counts as recognised at ``k`` when one of its ``k`` most similar database frames
(cosine similarity of the descriptors) lies on the same floor and within ``radius`` metres
of the query's true position. Queries with no database frame that close cannot be
recognised by any descriptor and are left out (the usual protocol of place recognition).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["RetrievalResult", "recall_at_k", "same_place"]


def same_place(
    pos_a: Tensor, pos_b: Tensor, floor_a: Tensor, floor_b: Tensor, radius: float
) -> Tensor:
    """``(A, B)`` bool: frame pairs on the same floor and within ``radius`` metres."""
    close = torch.cdist(pos_a.double(), pos_b.double()) <= radius
    return close & (floor_a.view(-1, 1) == floor_b.view(1, -1))


@dataclass
class RetrievalResult:
    """Recall at each k and how many queries counted.

    Attributes:
        recall: ``{k: share of the counted queries recognised at k}``.
        queries: queries with at least one database frame of the same place.
        skipped: queries left out (no database frame within the radius).
    """

    recall: dict[int, float]
    queries: int
    skipped: int


def recall_at_k(
    query: Tensor,
    database: Tensor,
    query_pos: Tensor,
    database_pos: Tensor,
    query_floor: Tensor,
    database_floor: Tensor,
    radius: float,
    ks: Sequence[int] = (1, 5),
) -> RetrievalResult:
    """Recall@k of ``(Q, D)`` descriptors against ``(N, D)`` database descriptors.

    Args:
        query: query descriptors (L2-normalised, or cosine is taken anyway).
        database: database descriptors.
        query_pos: ``(Q, 3)`` true positions of the queries (metres).
        database_pos: ``(N, 3)`` positions of the database frames.
        query_floor: ``(Q,)`` floors of the queries.
        database_floor: ``(N,)`` floors of the database frames.
        radius: metres within which two frames show the same place.
        ks: the k of recall@k; each must be >= 1.

    Raises:
        ValueError: shapes disagree, a k is < 1, or no query has a database frame within
            the radius.
    """
    if query.ndim != 2 or database.ndim != 2 or query.shape[1] != database.shape[1]:
        raise ValueError(
            f"descriptors must be (Q, D) and (N, D), got {tuple(query.shape)} and "
            f"{tuple(database.shape)}"
        )
    if len(query_pos) != len(query) or len(database_pos) != len(database):
        raise ValueError("one position per descriptor is needed")
    if any(k < 1 for k in ks):
        raise ValueError(f"recall@k needs k >= 1, got {list(ks)}")
    q = torch.nn.functional.normalize(query.double(), dim=1)
    d = torch.nn.functional.normalize(database.double(), dim=1)
    truth = same_place(query_pos, database_pos, query_floor, database_floor, radius)
    valid = truth.any(1)
    if not bool(valid.any()):
        raise ValueError(
            f"no query has a database frame within {radius} m on its floor: the runs do not "
            "overlap (check the sequences, floors or radius)"
        )
    k_max = min(max(ks), len(database))
    top = (q @ d.T).topk(k_max, dim=1).indices  # (Q, k_max)
    hits = torch.gather(truth, 1, top)[valid]  # (Q_valid, k_max)
    recall = {k: float(hits[:, : min(k, k_max)].any(1).double().mean()) for k in ks}
    n = int(valid.sum())
    return RetrievalResult(recall, n, int(len(query) - n))
