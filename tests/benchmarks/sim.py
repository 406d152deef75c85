"""Renderer throughput: frames per second at 128x128 with every bay of a floor occupied, CPU.

Prints one JSON line. ``frames_per_s`` is the better of 1 and 2 torch threads (both are
reported: on a shared 2-core machine one thread is often faster, because two threads wait
for each other whenever a neighbour's process holds a core). Each figure is the median of
``REPEATS`` timed passes over the same 48 views (centre camera, wide FOV, along the route on
floor 2), rendered in batches of 8.

Usage: ``python tests/benchmarks/sim.py``
"""

from __future__ import annotations

import json
import statistics
import time

import torch

from blindkit.sim.carpark import (
    DEFAULT_RIG,
    CarparkLayout,
    CarparkRenderer,
    TrajectoryConfig,
    camera_batch,
    drive,
    run_scene,
)

SIZE, VIEWS, BATCH, REPEATS = 128, 48, 8, 5


def main() -> None:
    lay = CarparkLayout()
    scene = run_scene(lay, "D1T1", occupancy=1.0, churn=0.0)
    cars_on_floor = int(((scene.box_floor == 2) & (scene.box_inst > 0)).sum()) // 5
    traj = drive(lay, TrajectoryConfig(spacing=0.5), seed=3)
    on_floor = (traj.level == 2).nonzero().squeeze(1)
    pick = on_floor[torch.linspace(0, len(on_floor) - 1, VIEWS).long()]
    views = camera_batch(DEFAULT_RIG[2], traj.rotation, traj.position, traj.level, SIZE).subset(
        pick
    )
    renderer = CarparkRenderer(scene)
    result: dict[str, object] = {
        "benchmark": "sim",
        "size": SIZE,
        "cars_on_floor": cars_on_floor,
        "bays_per_floor": len(lay.bay_rows) * lay.bays_per_row,
        "boxes_in_scene": int(scene.box_lo.shape[0]),
    }
    fps: dict[int, float] = {}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        renderer.render(views.subset(slice(0, BATCH)))  # warm-up
        times = []
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            for s in range(0, VIEWS, BATCH):
                renderer.render(views.subset(slice(s, s + BATCH)))
            times.append(time.perf_counter() - t0)
        fps[threads] = VIEWS / statistics.median(times)
        result[f"frames_per_s_{threads}thread"] = round(fps[threads], 1)
    best = max(fps, key=fps.__getitem__)
    result["frames_per_s"] = round(fps[best], 1)
    result["threads"] = best
    print(json.dumps(result))


if __name__ == "__main__":
    main()
