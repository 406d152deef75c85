"""Benchmark: batched overlay compositing vs per-sample OpenCV, and vs a training step.

Prints ONE JSON line:

* ``speedup_vs_opencv_128`` / ``_256``: time of compositing 64 backgrounds per sample with
  ``cv2.warpAffine`` plus alpha blending (what a DataLoader worker would do: uint8 images, one
  random affine cut-out each) divided by the time of one batched :class:`blindkit.data.Overlay`
  call on the same work (batch 64, one object per background, fp32), medians of repeats. The
  ``kornia_ms_*`` keys keep their name; they time ``Overlay`` (crop and paste since issue 11,
  kornia only for blur and colour);
* ``bound_vs_opencv_128`` / ``_256``: the OpenCV time divided by the part of an ``Overlay``
  call no compositing design can skip: allocating the three fresh outputs (image, soft and
  binary mask) and one ``grid_sample`` over exactly the crops ``Overlay`` plans for the same
  draw. Planning, making the grids and blending would have to cost nothing to reach it;
* ``speedup_vs_opencv_128_kornia_1thread``: the same with torch limited to one thread (on a
  shared CPU, intra-op threads wait on busy sibling cores);
* ``fraction_of_step_128``: batched compositing time divided by one :class:`BlindTask`
  training step (forward, backward, Adam) at batch 64, 128 px, default ``VQVAE2`` sizes, both in
  fp32 (``"precision": "32-true"``); ``fraction_of_step_128_bf16`` divides by a bf16-mixed step,
  measured only where the device computes in bf16 (:func:`blindkit.precision.native_bf16`;
  elsewhere ``null``: an emulated bf16 step is 14-22x slower than fp32 and says nothing).

Run: ``python tests/benchmarks/overlay.py [--device cuda] [--repeats 7] [--steps 3]``. The
OpenCV side always runs on the CPU (one thread, as in a worker); kornia runs on ``--device``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time
from collections.abc import Callable

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from blindkit.allocator import retain_freed_memory
from blindkit.data.overlay import Overlay, OverlayParams
from blindkit.data.overlay_plan import affine_matrices, crop_grid, plan_crops
from blindkit.models import VQVAE2
from blindkit.precision import native_bf16
from blindkit.tasks import BlindTask

BATCH, BANK, CANVAS = 64, 256, 64


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _median(fn: Callable[[], object], repeats: int, device: torch.device, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        _sync(device)
        t = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _bank(g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    yy, xx = torch.meshgrid(
        torch.linspace(-1, 1, CANVAS), torch.linspace(-1, 1, CANVAS), indexing="ij"
    )
    r = torch.rand(BANK, 1, 1, generator=g) * 0.4 + 0.6
    mask = ((xx**2 / r**2 + yy**2) <= 1).float().unsqueeze(1)
    rgb = torch.rand(BANK, 3, 1, 1, generator=g).expand(BANK, 3, CANVAS, CANVAS)
    return (rgb * 255).round().to(torch.uint8), (mask * 255).to(torch.uint8)


def _opencv_composite(
    backgrounds: list[np.ndarray], cutouts: list[np.ndarray], params: list[tuple[float, ...]]
) -> list[np.ndarray]:
    """Per sample: warp an RGBA cut-out with its own affine matrix, alpha-blend, back to uint8."""
    out = []
    for bg, co, (zoom, angle, cx, cy, flip) in zip(backgrounds, cutouts, params, strict=True):
        h, w = bg.shape[:2]
        a = math.radians(angle)
        f = -1.0 if flip else 1.0
        c, s = math.cos(a) * zoom, math.sin(a) * zoom
        m = np.array([[c * f, -s, 0.0], [s * f, c, 0.0]], np.float32)
        m[:, 2] = np.array([cx, cy]) - m[:, :2] @ np.array([(CANVAS - 1) / 2, (CANVAS - 1) / 2])
        warped = cv2.warpAffine(co, m, (w, h), flags=cv2.INTER_LINEAR, borderValue=(0, 0, 0, 0))
        alpha = warped[:, :, 3:4].astype(np.float32) * (1.0 / 255.0)
        blend = bg.astype(np.float32) * (1.0 - alpha) + warped[:, :, :3].astype(np.float32) * alpha
        out.append(blend.astype(np.uint8))
    return out


def _floor(
    size: int,
    p: OverlayParams,
    rgb: torch.Tensor,
    mask: torch.Tensor,
    device: torch.device,
    repeats: int,
) -> float:
    """Fresh outputs plus one ``grid_sample`` over the planned crops of draw ``p`` (seconds)."""
    valid = p.index >= 0
    zoom = p.scale[valid].double() * (size / CANVAS)
    mats = affine_matrices(
        zoom, p.angle[valid].double(), p.center[valid].double(), p.flip[valid], (CANVAS, CANVAS)
    )
    plan = plan_crops(mats, valid, (CANVAS, CANVAS), (size, size))
    src = (torch.cat([rgb, mask], 1).float() / 255)[p.index[valid][plan.order]].to(device)
    work = []
    coeffs = plan.coeffs.to(device, torch.float32)
    for s0, s1, sh, sw, _ in plan.groups:
        work.append((src[s0:s1], crop_grid(coeffs[s0:s1], sh, sw)))
    x = torch.rand(BATCH, 3, size, size).to(device)

    def floor() -> None:
        x.clone()
        torch.zeros(BATCH, 1, size, size, device=device)
        torch.zeros(BATCH, 1, size, size, device=device)
        for s, g in work:
            F.grid_sample(s, g, mode="bilinear", padding_mode="zeros", align_corners=True)

    return _median(floor, repeats, device)


def _compositing(
    size: int, device: torch.device, repeats: int, floor: bool = False
) -> tuple[float, float, float | None]:
    g = torch.Generator().manual_seed(0)
    rgb, mask = _bank(g)
    x = torch.rand(BATCH, 3, size, size, generator=g)
    overlay = Overlay(k_min=1, k_max=1, seed=0)
    xd, rgbd, maskd = x.to(device), rgb.to(device), mask.to(device)
    t_kornia = _median(lambda: overlay(xd, rgbd, maskd), repeats, device)
    p = overlay.sample(BATCH, BANK, (size, size), torch.Generator().manual_seed(1))
    zoom = (p.scale * size / CANVAS).tolist()
    params = [
        (
            zoom[b][0],
            float(p.angle[b, 0]),
            float(p.center[b, 0, 0]),
            float(p.center[b, 0, 1]),
            bool(p.flip[b, 0]),
        )
        for b in range(BATCH)
    ]
    bgs = [
        np.ascontiguousarray((x[b].permute(1, 2, 0).numpy() * 255).astype(np.uint8))
        for b in range(BATCH)
    ]
    rgba = torch.cat([rgb, mask], 1).permute(0, 2, 3, 1).numpy()
    cos = [np.ascontiguousarray(rgba[int(p.index[b, 0])]) for b in range(BATCH)]
    t_cv = _median(lambda: _opencv_composite(bgs, cos, params), repeats, torch.device("cpu"))
    t_floor = _floor(size, p, rgb, mask, device, repeats) if floor else None
    return t_kornia, t_cv, t_floor


def _train_step(device: torch.device, steps: int, bf16: bool) -> float:
    torch.manual_seed(0)
    task = BlindTask(VQVAE2()).to(device)
    opt = torch.optim.Adam(task.parameters(), lr=3e-4)
    g = torch.Generator().manual_seed(2)
    rgb, mask = _bank(g)
    x = torch.rand(BATCH, 3, 128, 128, generator=g)
    out = Overlay(k_min=1, k_max=2, seed=0)(x, rgb, mask)
    batch = {
        "image": x.to(device),
        "overlay": out.overlay.to(device),
        "overlay_mask": out.mask.to(device),
    }

    def step() -> None:
        opt.zero_grad(set_to_none=True)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            terms, _, _ = task.compute_losses(batch)  # type: ignore[arg-type]
        terms.total.backward()
        opt.step()

    return _median(step, steps, device, warmup=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument(
        "--allocator",
        choices=("retain", "system"),
        default="retain",
        help="retain: keep freed memory as blindkit commands do (blindkit.allocator)",
    )
    args = ap.parse_args()
    retained = args.allocator == "retain" and retain_freed_memory()
    device = torch.device(args.device)
    cv2.setNumThreads(1)  # a DataLoader worker's view
    k128, cv128, f128 = _compositing(128, device, args.repeats, floor=True)
    k256, cv256, f256 = _compositing(256, device, args.repeats, floor=True)
    assert f128 is not None and f256 is not None
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a shared box: one thread avoids waiting on a busy sibling core
    k128_1, _, _ = _compositing(128, device, args.repeats)
    torch.set_num_threads(threads)
    step32 = _train_step(device, args.steps, bf16=False)
    bf16 = native_bf16("gpu" if device.type == "cuda" else "cpu")
    step16 = _train_step(device, args.steps, bf16=True) if bf16 else None
    print(
        json.dumps(
            {
                "speedup_vs_opencv_128": round(cv128 / k128, 3),
                "speedup_vs_opencv_256": round(cv256 / k256, 3),
                "bound_vs_opencv_128": round(cv128 / f128, 3),
                "bound_vs_opencv_256": round(cv256 / f256, 3),
                "fraction_of_step_128": round(k128 / step32, 4),
                "fraction_of_step_128_bf16": round(k128 / step16, 4) if step16 else None,
                "speedup_vs_opencv_128_kornia_1thread": round(cv128 / k128_1, 3),
                "precision": "32-true",
                "allocator": "retain" if retained else "system",
                "kornia_ms_128": round(k128 * 1e3, 2),
                "kornia_ms_256": round(k256 * 1e3, 2),
                "kornia_ms_128_1thread": round(k128_1 * 1e3, 2),
                "opencv_ms_128": round(cv128 * 1e3, 2),
                "opencv_ms_256": round(cv256 * 1e3, 2),
                "floor_ms_128": round(f128 * 1e3, 2),
                "floor_ms_256": round(f256 * 1e3, 2),
                "step_ms_128_fp32": round(step32 * 1e3, 1),
                "step_ms_128_bf16": round(step16 * 1e3, 1) if step16 else None,
                "batch": BATCH,
                "device": str(device)
                if device.type != "cuda"
                else torch.cuda.get_device_name(device),
                "torch_threads": torch.get_num_threads(),
                "cpu": f"{platform.machine()} x{os.cpu_count()}",
            }
        )
    )


if __name__ == "__main__":
    main()
