"""Trajectory plots drawn with OpenCV: predicted against true positions in the ground plane."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from torch import Tensor

from blindkit.images import write_uint8

__all__ = ["plot_trajectories"]

_COLOURS = ((214, 39, 40), (31, 119, 180), (44, 160, 44), (148, 103, 189), (255, 127, 14))


def plot_trajectories(
    path: str | Path,
    truth: Tensor,
    predictions: Sequence[tuple[str, Tensor]],
    title: str = "",
    size: int = 640,
) -> Path:
    """Draw the true ``(N, 2+)`` path as a black line and each prediction as coloured dots.

    Args:
        path: the PNG to write.
        truth: true positions (x, y used).
        predictions: ``(label, (N, 2+) positions)`` per model.
        title: text at the top.
        size: canvas width in pixels.
    """
    pts = [truth[:, :2].double().cpu().numpy()] + [
        p[:, :2].double().cpu().numpy() for _, p in predictions
    ]
    allp = np.concatenate(pts)
    lo, hi = np.percentile(allp, 1, axis=0), np.percentile(allp, 99, axis=0)
    lo, hi = np.minimum(lo, pts[0].min(0)) - 2.0, np.maximum(hi, pts[0].max(0)) + 2.0
    span = max(hi[0] - lo[0], hi[1] - lo[1], 1e-6)
    top, margin = 28 + 18 * len(predictions), 12
    scale = (size - 2 * margin) / span
    height = int(top + margin + (hi[1] - lo[1]) * scale + margin)
    img = np.full((height, size, 3), 255, np.uint8)

    def px(p: np.ndarray) -> np.ndarray:
        x = margin + (p[:, 0] - lo[0]) * scale
        y = top + (hi[1] - p[:, 1]) * scale
        return np.stack([x, y], 1).round().astype(np.int32)

    for (_, p), c in zip(predictions, _COLOURS, strict=False):
        for q in px(p.double().cpu().numpy()[:, :2]):
            cv2.circle(img, (int(q[0]), int(q[1])), 2, c[::-1], -1, cv2.LINE_AA)
    cv2.polylines(img, [px(pts[0])], False, (0, 0, 0), 2, cv2.LINE_AA)
    cv2.putText(img, title, (margin, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    for i, ((label, _), c) in enumerate(zip(predictions, _COLOURS, strict=False)):
        y = 40 + 18 * i
        cv2.circle(img, (margin + 6, y - 4), 5, c[::-1], -1, cv2.LINE_AA)
        cv2.putText(
            img, label, (margin + 18, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA
        )
    cv2.putText(
        img, "truth", (size - 70, 40), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA
    )
    cv2.line(img, (size - 110, 36), (size - 78, 36), (0, 0, 0), 2)
    return write_uint8(path, img)
