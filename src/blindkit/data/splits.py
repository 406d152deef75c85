"""The train / held-out splits of a datamodule's sources, their subsets and their counts.

A :class:`Split` holds what one side of the held-out split gives: backgrounds (Z_c), natural
images (Z_c') and cut-out candidates, each with the source it came from.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from blindkit.data.source import ImageRef, ObjectRef, Source

__all__ = ["Pair", "Split", "check_unique_names", "count_per_source", "describe_splits"]

#: An image and the source it came from.
Pair = tuple[Source, ImageRef]


class Split:
    """The images and objects of one split (train or held-out)."""

    def __init__(self) -> None:
        self.backgrounds: list[Pair] = []
        self.naturals: list[Pair] = []
        self.objects: list[tuple[Source, ObjectRef]] = []

    def keep_class_images(self, n: int, seed: int) -> None:
        """Keep the naturals and cut-outs of ``n`` of the images that hold the class.

        A seeded subset by image (source name and key), so all the objects of one image stay
        or go together; the backgrounds are untouched. Nothing changes when ``n`` covers all.
        """
        keys = sorted(
            {(s.name, ref.key) for s, ref in self.naturals}
            | {(s.name, obj.image.key) for s, obj in self.objects}
        )
        if len(keys) <= n:
            return
        g = torch.Generator().manual_seed(seed)
        keep = {keys[i] for i in torch.randperm(len(keys), generator=g)[:n].tolist()}
        self.naturals = [(s, r) for s, r in self.naturals if (s.name, r.key) in keep]
        self.objects = [(s, o) for s, o in self.objects if (s.name, o.image.key) in keep]


def check_unique_names(sources: Sequence[Source]) -> None:
    """Refuse two sources of one name (``background_sources`` and messages name them).

    Raises:
        ValueError: naming both positions and the name.
    """
    seen: dict[str, int] = {}
    for i, src in enumerate(sources):
        if src.name in seen:
            raise ValueError(
                f"sources[{seen[src.name]}] and sources[{i}] are both named {src.name!r} "
                "(a source is named after its file unless it is given one): give each "
                "source its own name"
            )
        seen[src.name] = i


def count_per_source(train: Split, held_out: Split) -> dict[str, dict[str, int]]:
    """``{source name: {"train backgrounds": n, ..., "held-out objects": n}}``."""
    out: dict[str, dict[str, int]] = {}
    for side, split in (("train", train), ("held-out", held_out)):
        for kind, items in (
            ("backgrounds", split.backgrounds),
            ("naturals", split.naturals),
            ("objects", split.objects),
        ):
            for src, _ in items:
                counts = out.setdefault(src.name, {})
                counts[f"{side} {kind}"] = counts.get(f"{side} {kind}", 0) + 1
    return out


def describe_splits(
    class_set: str,
    train: Split,
    held_out: Split,
    sources: Sequence[str],
    per_source: dict[str, dict[str, int]],
    background_sources: Sequence[str] | None,
) -> str:
    """The totals of both splits and, with several sources, one line per source."""
    lines = [
        f"class set {class_set!r}: train {len(train.backgrounds)} backgrounds (Z_c), "
        f"{len(train.naturals)} natural (Z_c'), {len(train.objects)} cut-outs; held-out "
        f"{len(held_out.backgrounds)} / {len(held_out.naturals)} / {len(held_out.objects)}"
    ]
    if len(sources) > 1:
        for name in sources:
            c = per_source.get(name, {})
            used = background_sources is None or name in background_sources
            lines.append(
                f"  {name}: train {c.get('train backgrounds', 0)} / "
                f"{c.get('train naturals', 0)} / {c.get('train objects', 0)}; held-out "
                f"{c.get('held-out backgrounds', 0)} / {c.get('held-out naturals', 0)} / "
                f"{c.get('held-out objects', 0)}{'' if used else ' (not a background source)'}"
            )
    return "\n".join(lines)
