r"""A picture of what a blind model keeps: x_c, x_c', blind D(E(x_c')), non-blind D(E(x_c')).

The look that no score replaces: is the rest of the image still there? It reads an overlay
set (``blindkit data overlay-set`` or the quickstart's ``overlay_set/``), decodes the overlaid
images with both checkpoints, writes a grid of ``--n`` rows (columns: x_c, x_c', blind,
non-blind) scaled by ``--scale`` and prints one JSON line with the PSNR outside M of both
models on those rows (pooled over their pixels, not the per-image mean of ``evaluate``)::

    python tools/compare_grid.py --blind runs/quickstart/train/blind/.../last.ckpt \
        --nonblind runs/quickstart/train/nonblind/.../last.ckpt \
        --overlay-set runs/quickstart/overlay_set --out docs/img/quickstart_blind_vs_nonblind.png
"""

from __future__ import annotations

import argparse
import json

import cv2
import torch

from blindkit.checkpoint import load_vqvae
from blindkit.data.overlay_set import OverlaySet
from blindkit.evaluation.metrics import psnr_from_mse
from blindkit.images import make_grid, to_uint8, write_uint8


def main() -> None:
    """Write the grid and print the JSON line."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--blind", required=True, help="blind checkpoint")
    p.add_argument("--nonblind", required=True, help="non-blind checkpoint")
    p.add_argument("--overlay-set", required=True, help="overlay set folder")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--n", type=int, default=6, help="rows, spread over the set (6)")
    p.add_argument("--scale", type=int, default=3, help="nearest-neighbour upscaling (3)")
    args = p.parse_args()
    nets = [load_vqvae(args.blind), load_vqvae(args.nonblind)]
    ds = OverlaySet(args.overlay_set)
    items = [ds[i] for i in range(0, len(ds), max(1, len(ds) // args.n))][: args.n]
    x = torch.stack([it["image"] for it in items])
    xo = torch.stack([it["overlay"] for it in items])
    outside = (1 - torch.stack([it["overlay_mask"] for it in items])).expand_as(x)
    with torch.no_grad():
        recs = [net(xo)[0].clamp(0, 1) for net in nets]
    scores = []
    for r in recs:
        mse = ((r - x) ** 2 * outside).sum() / outside.sum()  # pooled over the rows
        scores.append(round(float(psnr_from_mse(mse)), 2))
    rows = [t for i in range(len(items)) for t in (x[i], xo[i], recs[0][i], recs[1][i])]
    grid = to_uint8(make_grid(torch.stack(rows), 4))
    grid = cv2.resize(grid, None, fx=args.scale, fy=args.scale, interpolation=cv2.INTER_NEAREST)
    write_uint8(args.out, grid)
    print(
        json.dumps(
            {
                "rows": len(items),
                "psnr_outside_blind": scores[0],
                "psnr_outside_nonblind": scores[1],
                "out": args.out,
            }
        )
    )


if __name__ == "__main__":
    main()
