"""``blindkit data carpark``: render the car park's runs and pretraining split to disk.

Layout of ``--out DIR``::

    DIR/carpark.json                       what was written (options, runs, cameras, intrinsics)
    DIR/<run>/<camera>/images/000123.png   frames (the number is the frame index of the run)
    DIR/<run>/<camera>/poses.csv           frame,floor,x,y,z,qw,qx,qy,qz (world frame)
    DIR/<run>/<camera>/instances.json      COCO instances of the cars (RLE)
    DIR/pretrain/{clean,overlay,mask}/     Siamese pairs: the same view without and with cars,
    DIR/pretrain/manifest.json             as a blindkit overlay set (blindkit.data.overlay_set)
    DIR/pretrain/instances.json            COCO: the cars of pretrain/overlay/ and, without
                                           annotations, the car-free pretrain/clean/ views
    DIR/preview.png                        with --preview: frames and masks per run

The pretraining split uses its own days (``101, 102, ...``) and seeds, so its cars and light
never appear in the evaluation runs.
"""

from __future__ import annotations

import json
import math
import os
import random
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from blindkit.data.overlay_set import write_overlay_set
from blindkit.downstream.pose import matrix_from_ypr
from blindkit.outputs import staged
from blindkit.progress import bar as progress_bar
from blindkit.sim.carpark.camera import (
    DEFAULT_RIG,
    PinholeCamera,
    at_height,
    camera_batch,
    find_camera,
    world_poses,
)
from blindkit.sim.carpark.cars import derive_seed
from blindkit.sim.carpark.export import CocoWriter, preview_grid, write_poses_csv, write_rgb
from blindkit.sim.carpark.layout import CarparkLayout
from blindkit.sim.carpark.render import CarparkRenderer
from blindkit.sim.carpark.scene import RunSpec, Scene, SimError, run_scene
from blindkit.sim.carpark.trajectory import TrajectoryConfig, drive

__all__ = ["CarparkData", "write_pretrain", "write_preview", "write_run"]

MANIFEST = "carpark.json"


@dataclass(frozen=True)
class CarparkData:
    """What a data set is made of (everything is recorded in ``carpark.json``).

    Args:
        size: image side in pixels (square images).
        floors: storeys.
        seed: base seed of the whole data set.
        occupancy: mean bay occupancy.
        churn: fraction of a day's cars that differ in each run.
        floor_cues: colour-code the floors (off by default: structurally identical floors).
        fog: fog density per metre.
        spacing: metres between frames along the route.
        map_yaw_deg: rotation of the world (map) frame against the building.
        batch: views rendered per call.
        device: render device.
        wall_bays: park in the bays along the outer walls too (``CarparkLayout.wall_bays``).
        car_scale: car size multiplier; 1 is the real sizes of ``CAR_SHAPES`` (4.0-5.0 m
            long, 1.75-1.95 m wide, 1.5-2.0 m tall; 4.5 x 1.8 x 1.6 m on average).
        camera_height: every camera this many metres above the road instead of on the
            vehicle's rig (1.45 m, the centre camera 1.5 m); ``None``: the rig's own.
        steady_occupancy: a run's arriving cars keep the day's occupancy (``False``: the
            original rate, which fills every bay of a run from an occupancy of 0.83 at a
            churn of 0.2, 0.91 at 0.1).

    The cars' settings (``occupancy``, ``churn``, ``wall_bays``, ``car_scale``,
    ``camera_height``, ``steady_occupancy``) are set together by
    :mod:`blindkit.sim.carpark.distraction`.
    """

    size: int = 128
    floors: int = 6
    seed: int = 0
    occupancy: float = 0.75
    churn: float = 0.1
    floor_cues: bool = False
    fog: float = 0.0
    spacing: float = 0.5
    map_yaw_deg: float = 45.0
    batch: int = 8
    device: str = "cpu"
    wall_bays: bool = False
    car_scale: float = 1.0
    camera_height: float | None = None
    steady_occupancy: bool = False

    def __post_init__(self) -> None:
        if not 0.0 <= self.occupancy <= 1.0:
            raise SimError(f"occupancy must be in [0, 1], got {self.occupancy}")
        if not 0.0 <= self.churn <= 1.0:
            raise SimError(f"churn must be in [0, 1], got {self.churn}")
        if not 0.0 < self.car_scale <= 2.0:
            raise SimError(f"car_scale must be in (0, 2], got {self.car_scale}")
        if self.camera_height is not None:
            at_height(DEFAULT_RIG[0], self.camera_height, 0.0)  # raises naming the key

    @property
    def layout(self) -> CarparkLayout:
        """The car park's layout."""
        return CarparkLayout(floors=self.floors)

    def camera(self, camera: PinholeCamera | str) -> PinholeCamera:
        """A rig camera as this data set mounts it (at ``camera_height`` when set)."""
        cam = find_camera(camera) if isinstance(camera, str) else camera
        if self.camera_height is None:
            return cam
        return at_height(cam, self.camera_height, TrajectoryConfig().rig_height)

    def scene(self, spec: RunSpec, floor_cues: bool | None = None) -> Scene:
        """The scene of run ``spec`` with this data set's cars (``floor_cues``: override)."""
        cues = self.floor_cues if floor_cues is None else floor_cues
        return run_scene(
            self.layout,
            spec,
            self.seed,
            self.occupancy,
            self.churn,
            cues,
            self.fog,
            wall_bays=self.wall_bays,
            car_scale=self.car_scale,
            steady_occupancy=self.steady_occupancy,
        )


def _noise_seed(*parts: int | str) -> int:
    return derive_seed(*parts) & 0x7FFFFFFF


def _update_manifest(out: Path, data: CarparkData, key: str, entry: dict[str, Any]) -> None:
    path = out / MANIFEST
    doc: dict[str, Any] = {}
    if path.is_file():
        try:
            doc = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise SimError(
                f"{path}: not valid JSON ({exc}); remove it or choose a new --out"
            ) from exc
    doc.setdefault("blindkit_carpark", 1)
    doc.setdefault("runs", {})
    old = doc.get("data")
    if old is not None:  # a manifest from before a field existed had its default
        old = {**asdict(CarparkData()), **old}
    if old is not None and old != asdict(data) and key != "pretrain":
        doc.setdefault("notes", []).append(f"{key} written with other options: {asdict(data)}")
    doc["data"] = asdict(data)
    doc["layout"] = asdict(data.layout)
    if key == "pretrain":
        doc["pretrain"] = entry
    else:
        doc["runs"][key] = entry
    tmp = path.with_name(f".{path.name}.writing")
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, path)  # never a half-written manifest


def write_run(
    out: str | Path,
    data: CarparkData,
    run: str | RunSpec,
    cameras: Sequence[str] = ("left", "right", "centre"),
    only_floors: Sequence[int] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Render one run (all its frames, per camera) to ``out/<run>/<camera>/``.

    Args:
        out: the data folder.
        data: how to render.
        run: ``D<day>T<trial>`` or a :class:`RunSpec` (its per-run ``churn`` and ``route``,
            e.g. ``D1T3c1r1``, written to ``out/D1T3``).
        cameras: rig cameras to render.
        only_floors: keep only the frames on these storeys (``None``: all).
        progress: show a progress bar.

    Returns:
        The run's entry of ``carpark.json``.
    """
    spec = RunSpec.parse(run) if isinstance(run, str) else run
    lay = data.layout
    cams_def = [data.camera(c) for c in cameras]
    scene = data.scene(spec)
    traj = drive(
        lay,
        TrajectoryConfig(spacing=data.spacing),
        derive_seed(data.seed, "drive", spec.route_name),
    )
    frames = torch.arange(len(traj))
    if only_floors is not None:
        bad = [f for f in only_floors if not 0 <= f < lay.floors]
        if bad:
            raise SimError(f"--only-floors {bad} out of range 0..{lay.floors - 1}")
        frames = frames[torch.isin(traj.level, torch.tensor(list(only_floors)))]
    renderer = CarparkRenderer(scene, device=data.device)
    with staged(Path(out) / spec.name) as tmp:  # a stopped run leaves the old one intact
        entry = _render_run(tmp, data, spec, cams_def, scene, renderer, traj, frames, progress)
    _update_manifest(Path(out), data, spec.name, entry)
    return entry


def _render_run(
    root: Path,
    data: CarparkData,
    spec: RunSpec,
    cams_def: list[Any],
    scene: Any,
    renderer: CarparkRenderer,
    traj: Any,
    frames: torch.Tensor,
    progress: bool,
) -> dict[str, Any]:
    entry: dict[str, Any] = {
        "day": spec.day,
        "trial": spec.trial,
        "cars": scene.num_cars,
        "cameras": {},
    }
    if spec.churn is not None:
        entry["churn"] = spec.churn
    if spec.route is not None:
        entry["route"] = spec.route_name
    for cam in cams_def:
        folder = root / cam.name
        (folder / "images").mkdir(parents=True, exist_ok=True)
        views = camera_batch(cam, traj.rotation, traj.position, traj.level, data.size).subset(
            frames
        )
        pos, quat = world_poses(views, data.map_yaw_deg)
        write_poses_csv(folder / "poses.csv", frames.tolist(), views.level, pos, quat)
        coco = CocoWriter()
        bar = progress_bar(total=len(views), desc=f"{spec.name} {cam.name}", disable=not progress)
        for s in range(0, len(views), data.batch):
            part = views.subset(slice(s, s + data.batch))
            noise = _noise_seed(data.seed, spec.route_name, cam.name, s)
            res = renderer.render(part, seed=noise)
            for i in range(len(part)):
                fid = int(frames[s + i])
                name = f"images/{fid:06d}.png"
                write_rgb(folder / name, res.rgb[i])
                coco.add(fid, name, res.instance[i], scene.car_uid)
            bar.update(len(part))
        bar.close()
        coco.write(folder / "instances.json", f"blindkit car park {spec.name} {cam.name}")
        entry["cameras"][cam.name] = {
            "frames": len(views),
            "hfov_deg": cam.hfov_deg,
            "intrinsics": list(cam.intrinsics(data.size, data.size)),
        }
    return entry


def _pretrain_views(
    data: CarparkData, day: int, n: int, rng: random.Random
) -> tuple[Any, list[int]]:
    """Random views on ``day``: route poses moved sideways and turned, on random cameras."""
    lay = data.layout
    traj = drive(lay, TrajectoryConfig(spacing=0.25), derive_seed(data.seed, "pretrain-drive", day))
    idx = torch.tensor([rng.randrange(len(traj)) for _ in range(n)])
    yaw = torch.tensor([math.radians(rng.uniform(-25, 25)) for _ in range(n)])
    side = torch.tensor([rng.uniform(-1.2, 1.2) for _ in range(n)])
    turn = matrix_from_ypr(yaw, torch.zeros(n), torch.zeros(n))
    rot = traj.rotation[idx] @ turn
    pos = traj.position[idx] + side[:, None] * traj.rotation[idx][:, :, 1]
    cam_ids = [rng.randrange(len(DEFAULT_RIG)) for _ in range(n)]
    return (rot, pos, traj.level[idx]), cam_ids


def write_pretrain(
    out: str | Path, data: CarparkData, n: int, days: int = 4, progress: bool = True
) -> Path:
    """Render ``n`` Siamese pairs (the same view without and with cars) on ``days`` new days.

    Half of the days have floor cues, so encoders see both painted and plain floors.

    Returns:
        The overlay-set folder ``out/pretrain``.
    """
    if n < 1 or days < 1:
        raise SimError(f"--pretrain needs n >= 1 and days >= 1, got {n} and {days}")
    root = Path(out) / "pretrain"
    coco = CocoWriter()
    rng = random.Random(derive_seed(data.seed, "pretrain"))
    per_day = [n // days + (1 if d < n % days else 0) for d in range(days)]
    bar = progress_bar(total=n, desc="pretrain pairs", disable=not progress)

    def samples() -> Iterator[dict[str, Any]]:
        sid = 0
        for d, count in enumerate(per_day):
            if count == 0:
                continue
            day = 101 + d
            spec = RunSpec(day, 1)
            scene = data.scene(spec, floor_cues=d % 2 == 1)
            renderer = CarparkRenderer(scene, device=data.device)
            (rot, pos, lvl), cam_ids = _pretrain_views(data, day, count, rng)
            for ci, cam in enumerate(map(data.camera, DEFAULT_RIG)):
                sel = torch.tensor([i for i, c in enumerate(cam_ids) if c == ci], dtype=torch.long)
                if len(sel) == 0:
                    continue
                views = camera_batch(cam, rot[sel], pos[sel], lvl[sel], data.size)
                for s in range(0, len(views), data.batch):
                    part = views.subset(slice(s, s + data.batch))
                    seed = _noise_seed(data.seed, "pretrain", day, cam.name, s)
                    full = renderer.render(part, cars=True, seed=seed)
                    empty = renderer.render(part, cars=False, seed=seed)
                    for i in range(len(part)):
                        coco.add(sid, f"overlay/{sid:06d}.png", full.instance[i], scene.car_uid)
                        sid += 1
                        yield {
                            "image": empty.rgb[i],
                            "overlay": full.rgb[i],
                            "overlay_mask": full.class_mask[i],
                            "class_name": "car",
                            "record": {"day": day, "camera": cam.name, "floor": int(part.level[i])},
                        }
                    bar.update(len(part))

    meta = {
        "source": "blindkit.sim.carpark",
        "data": asdict(data),
        "days": list(range(101, 101 + days)),
    }
    write_overlay_set(root, samples(), meta, seed=data.seed, overwrite=True)
    bar.close()
    # The car-free views are COCO images without annotations: Z_c for CocoInstances.
    for sid in range(n):
        coco.add_image(n + sid, f"clean/{sid:06d}.png", data.size, data.size)
    coco.write(root / "instances.json", "blindkit car park pretraining split (overlay images)")
    _update_manifest(Path(out), data, "pretrain", {"pairs": n, "days": meta["days"]})
    return root


def write_preview(
    path: Path, data: CarparkData, runs: Sequence[str], camera: str = "centre", per_run: int = 5
) -> Path:
    """A picture of ``per_run`` frames per run (spread over the floors) and their car masks."""
    lay = data.layout
    rows = []
    cam = data.camera(camera)
    for run in runs:
        spec = RunSpec.parse(run)
        scene = data.scene(spec)
        traj = drive(
            lay,
            TrajectoryConfig(spacing=data.spacing),
            derive_seed(data.seed, "drive", spec.route_name),
        )
        pick = torch.linspace(len(traj) * 0.03, len(traj) * 0.9, per_run).long()
        views = camera_batch(cam, traj.rotation, traj.position, traj.level, data.size).subset(pick)
        res = CarparkRenderer(scene, device=data.device).render(views)
        floors = ",".join(str(int(v)) for v in views.level)
        rows.append((f"{spec.name} {camera}, floors {floors}", res.rgb, res.instance))
    return preview_grid(rows, path)
