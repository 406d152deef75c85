"""``ProceduralOccluders``: random textured polygons as cut-outs, no files needed.

Each occluder is a star-shaped polygon with a procedural texture (flat, stripes, checker,
smooth noise or a gradient) in two random colours, with its own augmentation: the texture's
orientation, period and brightness are drawn per occluder. Occluder ``i`` is a function of
``(seed, i)`` only, so a run is reproducible and DataLoader workers need no shared state.

Use it beside a source of backgrounds (``image-folder``, ``coco``) and a class set that names
its class (``occluders``), to train an encoder blind to occluders: its latent is the same
with and without things in front of the scene.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import cv2
import numpy as np
import torch
from torch import Tensor

from blindkit.data import ClassSet
from blindkit.data.errors import DataError
from blindkit.data.source import (
    BadSampleLog,
    ImageRef,
    ObjectRef,
    Source,
    SourceIndex,
    crop_to_mask,
)
from blindkit.registry import register

__all__ = ["TEXTURES", "ProceduralOccluders", "Texture", "occluder"]

Texture = Literal["flat", "stripes", "checker", "noise", "gradient"]
TEXTURES: tuple[Texture, ...] = ("flat", "stripes", "checker", "noise", "gradient")


def _texture(
    kind: str, size: int, c1: np.ndarray, c2: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    theta = rng.uniform(0.0, math.pi)
    period = rng.uniform(3.0, max(4.0, size / 4))
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    u = xx * math.cos(theta) + yy * math.sin(theta)
    v = -xx * math.sin(theta) + yy * math.cos(theta)
    if kind == "flat":
        t = np.zeros((size, size), np.float32)
    elif kind == "stripes":
        t = (np.sin(2 * math.pi * u / period) > 0).astype(np.float32)
    elif kind == "checker":
        t = ((np.floor(u / period) + np.floor(v / period)) % 2).astype(np.float32)
    elif kind == "noise":
        cells = max(2, round(size / period))
        low = rng.uniform(0, 1, (cells, cells)).astype(np.float32)
        t = cv2.resize(low, (size, size), interpolation=cv2.INTER_CUBIC).clip(0, 1)
    else:  # gradient
        t = (u - u.min()) / max(float(u.max() - u.min()), 1e-6)
    return c1[None, None] * (1 - t[..., None]) + c2[None, None] * t[..., None]


def occluder(
    index: int,
    size: int = 64,
    vertices: tuple[int, int] = (3, 9),
    textures: Sequence[str] = TEXTURES,
    brightness: float = 0.2,
    seed: int = 0,
) -> tuple[Tensor, Tensor]:
    """Occluder ``index``: ``(3, size, size)`` colours in ``[0, 1]`` and a ``(1, size, size)`` mask.

    Args:
        index: which occluder (with ``seed``, it fixes every random choice).
        size: canvas side.
        vertices: smallest and largest vertex count.
        textures: texture kinds to draw from.
        brightness: brightness jitter, a factor in ``[1 - b, 1 + b]``.
        seed: seed of the whole set.
    """
    rng = np.random.default_rng([seed, index])
    n = int(rng.integers(vertices[0], vertices[1] + 1))
    step = 2 * math.pi / n  # evenly spread vertices, jittered: star-shaped, never a sliver
    angles = rng.uniform(0, 2 * math.pi) + step * (np.arange(n) + rng.uniform(-0.35, 0.35, n))
    radii = size / 2 * rng.uniform(0.45, 0.95, n)
    c = (size - 1) / 2
    pts = np.stack([c + radii * np.cos(angles), c + radii * np.sin(angles)], 1)
    mask = np.zeros((size, size), np.uint8)
    cv2.fillPoly(mask, [np.round(pts).astype(np.int32)], 1)
    kind = str(textures[int(rng.integers(len(textures)))])
    c1, c2 = rng.uniform(0, 1, 3).astype(np.float32), rng.uniform(0, 1, 3).astype(np.float32)
    rgb = _texture(kind, size, c1, c2, rng) * rng.uniform(1 - brightness, 1 + brightness)
    colour = torch.from_numpy(np.ascontiguousarray(rgb.clip(0, 1).transpose(2, 0, 1))).float()
    return colour, torch.from_numpy(mask.astype(np.float32))[None]


@register("overlay_source", "procedural-occluders")
class ProceduralOccluders(Source):
    """``count`` random textured polygons, cut-outs of the class ``class_name``.

    The source has no images of its own (no Z_c, no Z_c'): pair it with a background source.
    The held-out split hashes each occluder's key, so validation pastes occluders that
    training never saw.

    Args:
        count: number of occluders.
        size: side of each occluder's canvas (pixels).
        vertices: ``[min, max]`` vertex count of the polygons (at least 3).
        textures: texture kinds to draw from.
        brightness: per-occluder brightness jitter.
        class_name: the occluders' class; the datamodule's class set must name it.
        seed: seed of the set.
        name: label for messages and keys.

    Raises:
        ValueError: a bad count, size, vertex range or texture.
    """

    def __init__(
        self,
        count: int = 256,
        size: int = 64,
        vertices: tuple[int, int] = (3, 9),
        textures: list[Texture] | None = None,
        brightness: float = 0.2,
        class_name: str = "occluder",
        seed: int = 0,
        name: str = "occluders",
    ) -> None:
        super().__init__(name)
        textures = list(textures) if textures is not None else list(TEXTURES)
        if count < 1 or size < 8:
            raise ValueError(f"count must be >= 1 and size >= 8, got {count} and {size}")
        if not 3 <= vertices[0] <= vertices[1]:
            raise ValueError(
                f"vertices must be [min, max] with 3 <= min <= max, got {list(vertices)}"
            )
        bad = [t for t in textures if t not in TEXTURES]
        if bad or not textures:
            raise ValueError(f"unknown textures {bad}; choose from {', '.join(TEXTURES)}")
        self.count, self.size, self.vertices = count, size, (int(vertices[0]), int(vertices[1]))
        self.textures, self.brightness = textures, brightness
        self.class_name, self.seed = class_name, seed

    def list_categories(self) -> list[str]:
        """The one class this source makes (``class_name``), for ``blindkit recipe validate``."""
        return [self.class_name]

    def scan(self, class_set: ClassSet | None, bad: BadSampleLog) -> SourceIndex:
        if class_set is None:
            raise DataError(f"{self.name}: ProceduralOccluders needs a class set")
        class_set.resolve({0: self.class_name}, source=self.name, strict=False)
        index = SourceIndex(classes=[self.class_name], categories=[self.class_name])
        for i in range(self.count):
            key = f"{self.name}/{i:06d}"
            ref = ImageRef(key, f"{self.name}:{i}", str(i), (self.size, self.size))
            index.objects.append(ObjectRef(ref, str(i), self.class_name))
        return index

    def load_image(self, ref: ImageRef) -> Tensor:
        return occluder(
            int(ref.image_id), self.size, self.vertices, self.textures, self.brightness, self.seed
        )[0]

    def load_objects(
        self, ref: ImageRef, objects: Sequence[ObjectRef]
    ) -> list[tuple[Tensor, Tensor]]:
        rgb, mask = occluder(
            int(ref.image_id), self.size, self.vertices, self.textures, self.brightness, self.seed
        )
        return [crop_to_mask(rgb, mask, f"{self.name}: occluder {ref.image_id}")] * len(objects)
