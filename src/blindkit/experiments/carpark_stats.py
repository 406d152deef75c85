"""Seeds of ``blindkit experiment carpark``: mean and spread per cell, and which row is ahead.

Every figure of a run is a nested dictionary of floats (``table -> model -> column``). With
``N`` training seeds the report shows, per cell, the mean over the seeds and the sample
standard deviation (``N - 1`` in the denominator), and marks a row as *ahead* in a column
only where it is the lowest and its gap to the next lowest row exceeds the sum of the two
rows' standard deviations (their mean +- sd intervals do not overlap). One seed has no
spread, so with one seed no row is marked.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["aggregate", "ahead", "mean_sd"]


def mean_sd(values: Sequence[float]) -> tuple[float, float | None]:
    """Mean and sample standard deviation (``None`` for a single value).

    Raises:
        ValueError: ``values`` is empty.
    """
    if not values:
        raise ValueError("mean of no values")
    n = len(values)
    mean = math.fsum(values) / n
    if n == 1:
        return mean, None
    var = math.fsum((v - mean) ** 2 for v in values) / (n - 1)
    return mean, math.sqrt(var)


def aggregate(per_seed: Sequence[Mapping[str, Any]]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Means and standard deviations of nested dictionaries of numbers, leaf by leaf.

    Args:
        per_seed: one dictionary per seed, all of the same shape (leaves are numbers).

    Returns:
        ``(mean, sd)``, both of that shape; ``sd``'s leaves are ``None`` for one seed.

    Raises:
        ValueError: the seeds' dictionaries differ in their keys (names the key path).
    """
    return _walk(per_seed, "")


def _walk(items: Sequence[Any], path: str) -> tuple[Any, Any]:
    first = items[0]
    if isinstance(first, Mapping):
        keys = list(first)
        for it in items[1:]:
            if not isinstance(it, Mapping) or list(it) != keys:
                raise ValueError(f"seeds disagree on the keys of {path or 'the results'}")
        mean, sd = {}, {}
        for k in keys:
            mean[k], sd[k] = _walk([it[k] for it in items], f"{path}/{k}")
        return mean, sd
    return mean_sd([float(v) for v in items])


def ahead(means: Mapping[str, float], sds: Mapping[str, float | None] | None = None) -> str | None:
    """The row ahead in a column (lowest mean, gap to the next row above both spreads).

    Args:
        means: row -> mean (lower is better).
        sds: row -> standard deviation (``None``: unknown, e.g. one seed).

    Returns:
        The row's name, or ``None`` where no row is ahead (fewer than two rows, a tie, or a
        gap within the spread, or an unknown spread).
    """
    if len(means) < 2:
        return None
    order = sorted(means, key=lambda m: means[m])
    best, nxt = order[0], order[1]
    spread_best = None if sds is None else sds.get(best)
    spread_next = None if sds is None else sds.get(nxt)
    if spread_best is None or spread_next is None:
        return None
    gap = means[nxt] - means[best]
    return best if gap > spread_best + spread_next else None
