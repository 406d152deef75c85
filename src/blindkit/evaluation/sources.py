"""Where evaluation images come from: a fixed overlay set, or a recipe's validation data.

A fixed overlay set (``blindkit data overlay-set``, format in
:mod:`blindkit.data.overlay_set`) is the protocol of the paper's Table IV: the same
``(x_c, x_c', M)`` triples for every model, scored per class. A recipe's datamodule is the
quick alternative (its ``val_dataloader``); its images are one class, named ``all``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from torch import Tensor
from torch.utils.data import DataLoader, Subset

from blindkit.errors import BlindkitError

__all__ = ["EvalSource", "EvaluationError", "overlay_set_sources", "recipe_sources"]

RECIPE_CLASS = "all"


class EvaluationError(BlindkitError, ValueError):
    """Evaluation inputs are unusable; the message names the file, key or class."""


@dataclass
class EvalSource:
    """The images of one class.

    Attributes:
        class_name: the class the overlays show.
        loader: yields dicts with ``image``, ``overlay``, ``overlay_mask`` batches.
        max_images: stop after this many images (``None``: all).
        compose: turns a loader batch without ``overlay`` into one with it (a datamodule
            that pastes the objects on the device, as :class:`~blindkit.data.BlindDataModule`
            does in ``on_after_batch_transfer``); ``None`` when batches are complete.
        channels: channels of the images (``None``: not known before the first batch).
    """

    class_name: str
    loader: Any
    max_images: int | None = None
    compose: Callable[[dict[str, Any]], dict[str, Any]] | None = None
    channels: int | None = None

    def __len__(self) -> int:
        """Batches :meth:`batches` will yield (for progress bars); 0 when unknown."""
        try:
            n = len(self.loader)
        except TypeError:
            return 0
        size = getattr(self.loader, "batch_size", None)
        if self.max_images is not None and size:
            n = min(n, math.ceil(self.max_images / size))
        return n

    def batches(self) -> Iterator[tuple[Tensor, Tensor, Tensor]]:
        """``(x_c, x_c', M)`` batches, cut at ``max_images``."""
        seen = 0
        for batch in self.loader:
            if self.compose is not None and "overlay" not in batch:
                batch = self.compose(batch)
            for key in ("image", "overlay", "overlay_mask"):
                if key not in batch:
                    raise EvaluationError(
                        f"class {self.class_name!r}: batch has no {key!r}; got {sorted(batch)}"
                    )
            x_c, x_o, m = batch["image"], batch["overlay"], batch["overlay_mask"]
            if self.max_images is not None:
                take = self.max_images - seen
                if take <= 0:
                    return
                x_c, x_o, m = x_c[:take], x_o[:take], m[:take]
            seen += x_c.shape[0]
            yield x_c, x_o, m


def _channels(sample: Any, batch: bool = False) -> int | None:
    """Channels of a sample's (or a batch's) ``image``; ``None`` when it has none."""
    image = sample.get("image") if isinstance(sample, dict) else None
    ndim = 4 if batch else 3
    return int(image.shape[-3]) if isinstance(image, Tensor) and image.ndim == ndim else None


def overlay_set_sources(
    root: str | Path, batch_size: int = 16, max_images: int | None = None
) -> tuple[list[EvalSource], dict[str, Any]]:
    """One source per class of a fixed overlay set.

    Returns:
        ``(sources, info)`` with ``info = {"source", "path", "size"}``.

    Raises:
        EvaluationError: the folder is not an overlay set (the data module's own
            ``OverlaySetError`` names the file).
    """
    from blindkit.data.overlay_set import OverlaySet

    root = Path(root)
    full = OverlaySet(root)
    if not full.classes:
        raise EvaluationError(f"overlay set {root} lists no classes in its manifest")
    sources = []
    for name in full.classes:
        ds: Any = OverlaySet(root, class_name=name)
        if max_images is not None:
            ds = Subset(ds, range(min(max_images, len(ds))))
        channels = _channels(ds[0]) if len(ds) else None
        loader = DataLoader(ds, batch_size=batch_size, shuffle=False)
        sources.append(EvalSource(name, loader, channels=channels))
    size = [int(v) for v in full.manifest.get("size", [0, 0])]
    return sources, {"source": "overlay_set", "path": str(root), "size": size}


def recipe_sources(
    config: str | Path, max_images: int | None = None
) -> tuple[list[EvalSource], dict[str, Any]]:
    """The validation data of a recipe's ``data`` node, as one class named ``all``.

    Raises:
        EvaluationError: the recipe has no ``data`` node or it cannot be built.
    """
    from blindkit.engine import EngineError, build_datamodule
    from blindkit.recipe import RecipeError
    from blindkit.registry import load_plugins

    load_plugins()
    try:
        dm = build_datamodule([config])
    except (RecipeError, EngineError) as exc:
        raise EvaluationError(str(exc)) from None
    dm.prepare_data()
    dm.setup("validate")
    loader = dm.val_dataloader()
    first = next(iter(loader), None)
    if first is None:
        raise EvaluationError(
            f"{config}: the recipe's validation data is empty (its held-out split holds no image)"
        )
    size = [int(v) for v in first["image"].shape[-2:]] if "image" in first else [0, 0]
    compose = None
    make_pairs = getattr(dm, "compose", None)
    if callable(make_pairs):  # pairs made on the device, as in training

        def compose(batch: dict[str, Any]) -> dict[str, Any]:
            return dict(make_pairs(batch, train=False)[0])

    source = EvalSource(RECIPE_CLASS, loader, max_images, compose, _channels(first, batch=True))
    return [source], {"source": "recipe", "path": str(config), "size": size}
