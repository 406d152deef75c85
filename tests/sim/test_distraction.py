"""Distraction as a parameter of the simulator: the levels reach the renders, and their measure.

Renders are tiny (32 px, one or two storeys, a frame every 6 m). The hashes of the default
render were taken on the code before distraction existed (2026-12-24, torch 2.13 CPU): the
defaults must keep drawing exactly those frames.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from pycocotools import mask as mask_utils

from blindkit.sim.carpark import (
    DEFAULT_RIG,
    CarparkLayout,
    CarparkRenderer,
    ParkedCar,
    RunSpec,
    SimError,
    TrajectoryConfig,
    build_scene,
    camera_batch,
    drive,
    run_scene,
)
from blindkit.sim.carpark.camera import at_height
from blindkit.sim.carpark.cars import derive_seed
from blindkit.sim.carpark.distraction import (
    LEVELS,
    Distraction,
    car_fraction,
    changed_fraction,
    level,
    new_car_fraction,
)
from blindkit.sim.carpark.scene import Lighting
from blindkit.sim.carpark.writer import CarparkData, write_pretrain, write_run

#: sha256 of the written files (carpark.json and manifests aside) before this change.
BEFORE = {
    "D1T1": "714a00004181df65fe143b6c905a120f40bdec1ff1b41c90f7869c336e1971ea",
    "D1T3": "30ee8ddfa2f8fdf1f34e65b1db8cd21a136b778fca46bbcd335fd24819bd481e",
    "pretrain": "c4a83b94631fb1f5757b2304dfe3a4b9fcf7145b6bf1c7ad0227c307c9b99b41",
}


def tree_hash(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.name != "carpark.json" and "manifest" not in p.name:
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def test_defaults_render_bit_identical_to_before(tmp_path):
    data = CarparkData(size=32, floors=2, spacing=6.0)
    assert level("today").apply(data) == data
    for run in ("D1T1", "D1T3c1r1"):
        write_run(tmp_path, data, run, cameras=("centre", "left"), progress=False)
    write_pretrain(tmp_path, CarparkData(size=32, floors=2), 4, days=2, progress=False)
    got = {k: tree_hash(tmp_path / k) for k in BEFORE}
    assert got == BEFORE


def test_levels_and_unknown_level():
    assert {"today", "busy", "full"} <= set(LEVELS)
    assert LEVELS["today"] == Distraction()
    for name, lv in LEVELS.items():
        assert lv.name == name and level(name) is lv
        assert lv.car_scale == 1.0, "levels keep real car sizes"
    busy, full = LEVELS["busy"], LEVELS["full"]
    assert busy.wall_bays and full.wall_bays and full.occupancy >= 0.95 > busy.occupancy >= 0.85
    with pytest.raises(SimError, match=r"unknown distraction level 'packed'.*today, busy, full"):
        level("packed")


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"car_scale": 0.0}, "car_scale"),
        ({"camera_height": 4.0}, "camera_height"),
        ({"occupancy": 1.5}, "occupancy"),
        ({"churn": -0.1}, "churn"),
    ],
)
def test_bad_settings_name_the_key(kwargs, key):
    with pytest.raises(SimError, match=key):
        CarparkData(**kwargs)
    with pytest.raises(SimError, match=key):
        Distraction("bad", **kwargs)


def test_wall_bays_add_cars_where_there_were_none():
    lay = CarparkLayout(floors=1)
    assert len(lay.bay_slots()) == 64 and len(lay.bay_slots(True)) == 76
    # A view from the east end of aisle 1 towards the south wall, past the last bay (x > 46).
    rot = torch.tensor([[[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])  # facing -y
    cams = camera_batch(DEFAULT_RIG[2], rot, torch.tensor([[51.0, 8.0, 1.45]]), torch.zeros(1), 32)
    seen = []
    for wall in (False, True):
        scene = run_scene(lay, "D1T1", occupancy=1.0, churn=0.0, wall_bays=wall)
        out = CarparkRenderer(scene).render(cams)
        seen.append(float((out.instance > 0).float().mean()))
    assert seen[0] < 0.05 and seen[1] > seen[0] + 0.1, seen
    walls = run_scene(lay, "D1T1", occupancy=1.0, churn=0.0, wall_bays=True)
    assert walls.num_cars > run_scene(lay, "D1T1", occupancy=1.0, churn=0.0).num_cars


def _one_car_area(scale: float) -> int:
    lay = CarparkLayout(floors=1)
    # A saloon (4.6 m) whose front stays at one place, so only its size changes in the view.
    car = ParkedCar(0, 0, 7, 0, (0.6, 0.6, 0.6), True, 0.0, 0.3 + 4.6 * (1 - scale), uid=7)
    scene = build_scene(lay, [car], Lighting(), car_scale=scale)
    # 12 m away across the aisle, looking at the car's front (south, -y).
    rot = torch.tensor([[[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])
    pos = torch.tensor([[lay.bay_x0 + 7.5 * lay.bay_width, 16.0, 1.45]])  # no pillar between
    cams = camera_batch(DEFAULT_RIG[0], rot, pos, torch.zeros(1), 96)
    out = CarparkRenderer(scene).render(cams)
    return int((out.instance > 0).sum())


def test_car_scale_changes_the_mask_area_by_its_square():
    base = _one_car_area(1.0)
    assert base > 150
    # Within 8 %: the cabin, further back, grows a little less in the view than the front.
    for s in (0.8, 1.25):
        assert _one_car_area(s) / base == pytest.approx(s * s, rel=0.08)


def test_camera_height_lowers_the_camera_and_its_floor_depth(layout):
    traj = drive(layout, TrajectoryConfig(spacing=2.0), seed=3)
    pick = torch.arange(4, 8)  # along aisle 2, straight
    cam = DEFAULT_RIG[2]
    assert cam.offset[2] + 1.45 == pytest.approx(1.5)
    low = at_height(cam, 0.6, 1.45)
    scene = run_scene(layout, "D1T1", cars=False)
    r = CarparkRenderer(scene)
    outs = []
    for c in (cam, low):
        views = camera_batch(c, traj.rotation, traj.position, traj.level, 32).subset(pick)
        outs.append((views, r.render(views)))
    (v_hi, o_hi), (v_lo, o_lo) = outs
    assert torch.allclose(v_hi.position[:, 2] - v_lo.position[:, 2], torch.tensor(0.9), atol=1e-2)
    # The bottom row sees the floor: its depth scales with the camera's height.
    ratio = o_lo.depth[:, -1, 12:20] / o_hi.depth[:, -1, 12:20]
    assert ratio.mean().item() == pytest.approx(0.6 / 1.5, rel=0.1)
    # Floor and ceiling trade places in the frame: at 1.5 m the ceiling (1.2 m above) is
    # nearer than the floor at the frame's top and bottom edges, at 0.6 m it is farther.
    top_hi, bottom_hi = o_hi.depth[:, 0, 12:20].mean(), o_hi.depth[:, -1, 12:20].mean()
    top_lo, bottom_lo = o_lo.depth[:, 0, 12:20].mean(), o_lo.depth[:, -1, 12:20].mean()
    assert top_hi < bottom_hi and top_lo > 1.5 * bottom_lo


def test_churn_and_occupancy_reach_run_scene():
    lay = CarparkLayout(floors=6)
    share = {}
    for name in ("today", "busy"):
        d = LEVELS[name].apply(CarparkData(floors=6))
        a, b = d.scene(RunSpec(1, 1)), d.scene(RunSpec(1, 2))
        ua, ub = set(a.car_uid.values()), set(b.car_uid.values())
        share[name] = len(ua & ub) / len(ua)
        slots = len(lay.bay_slots(d.wall_bays)) * lay.floors
        assert a.num_cars / slots == pytest.approx(d.occupancy, abs=0.08)
    # Both runs keep each of the day's cars with probability 1 - churn.
    assert share["today"] == pytest.approx(0.9**2 * 0.75 / 0.77, abs=0.05)
    assert share["busy"] == pytest.approx(0.8**2, abs=0.06)


def test_carpark_json_records_the_settings_and_poses_follow(tmp_path):
    base = CarparkData(size=32, floors=1, spacing=8.0)
    for name in ("today", "full-robot"):
        data = LEVELS[name].apply(base)
        write_run(tmp_path / name, data, "D1T1", cameras=("centre",), progress=False)
        doc = json.loads((tmp_path / name / "carpark.json").read_text())["data"]
        assert {k: doc[k] for k in ("occupancy", "churn", "wall_bays", "car_scale")} == {
            "occupancy": data.occupancy,
            "churn": data.churn,
            "wall_bays": data.wall_bays,
            "car_scale": data.car_scale,
        }
        assert doc["camera_height"] == data.camera_height
    z = [np.loadtxt(tmp_path / n / "D1T1/centre/poses.csv", delimiter=",", skiprows=1)[:, 4]
         for n in ("today", "full-robot")]  # fmt: skip
    assert np.allclose(z[0] - z[1], 0.9, atol=0.02)


# ---------------------------------------------------------------- the fractions, by hand
@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("distraction")
    data = CarparkData(size=32, floors=1, spacing=6.0, occupancy=0.9)
    for run in ("D1T1", "D1T2", "D1T3c1r1"):
        write_run(out, data, run, cameras=("centre",), progress=False)
    return out, data


def _rendered_tracks(data: CarparkData, run: str) -> np.ndarray:
    """The run's ``(F, H, W)`` car identities straight from the renderer (not from the files)."""
    spec = RunSpec.parse(run)
    scene = data.scene(spec)
    traj = drive(
        data.layout,
        TrajectoryConfig(spacing=data.spacing),
        derive_seed(data.seed, "drive", spec.route_name),
    )
    views = camera_batch(data.camera("centre"), traj.rotation, traj.position, traj.level, 32)
    inst = CarparkRenderer(scene).render(views).instance.numpy()
    uid = np.zeros(inst.max() + 1, dtype=np.int64)
    for i, u in scene.car_uid.items():
        uid[i] = u
    tracks = uid[inst]
    for f in range(len(tracks)):  # the writer leaves out instances under 4 pixels
        ids, counts = np.unique(inst[f], return_counts=True)
        for i, c in zip(ids, counts, strict=True):
            if i and c < 4:
                tracks[f][inst[f] == i] = 0
    return tracks


def test_car_fraction_by_hand(runs):
    out, data = runs
    for run, folder in (("D1T1", "D1T1"), ("D1T3c1r1", "D1T3")):
        expected = float((_rendered_tracks(data, run) > 0).mean())
        assert expected > 0.02
        assert car_fraction(out / folder, "centre") == pytest.approx(expected, abs=1e-9)


def test_changed_fraction_by_hand(runs, tmp_path):
    out, data = runs
    a, b = _rendered_tracks(data, "D1T1"), _rendered_tracks(data, "D1T3c1r1")
    expected = float((a != b).mean())
    got = changed_fraction(out / "D1T1", out / "D1T3", "centre")
    assert got == pytest.approx(expected, abs=1e-9)
    # Every car was redrawn: the union of the two runs' car masks.
    assert got == pytest.approx(float(((a > 0) | (b > 0)).mean()), abs=1e-9)
    # Known answers: a run against itself, and against a copy of itself.
    shutil.copytree(out / "D1T1", tmp_path / "copy")
    assert changed_fraction(out / "D1T1", out / "D1T1", "centre") == 0.0
    assert changed_fraction(out / "D1T1", tmp_path / "copy", "centre") == 0.0
    with pytest.raises(SimError, match="do not share their views"):
        changed_fraction(out / "D1T1", out / "D1T2", "centre")


def test_new_car_fraction(runs):
    out, _ = runs
    assert new_car_fraction(out / "D1T1", out / "D1T1", "centre") == 0.0
    # D1T3c1r1 shares no car with D1T1: every one of its car pixels is new.
    redrawn = new_car_fraction(out / "D1T1", out / "D1T3", "centre")
    assert redrawn == pytest.approx(car_fraction(out / "D1T3", "centre"), abs=1e-12)
    # Same day, churn 0.1: few of D1T1's car pixels are new against D1T2.
    same_day = new_car_fraction(out / "D1T2", out / "D1T1", "centre")
    assert 0.0 < same_day < 0.5 * car_fraction(out / "D1T1", "centre")


def test_fractions_on_a_hand_written_run(tmp_path):
    """Two 4 x 4 frames with known masks: 8 car pixels of 32, 5 changed in the other run."""

    def write(folder: Path, masks: list[list[tuple[int, int, int]]]) -> None:
        cam = folder / "centre"
        cam.mkdir(parents=True)
        (cam / "poses.csv").write_text("frame,floor,x,y,z,qw,qx,qy,qz\n0,0,0,0,0,1,0,0,0\n")
        images, anns = [], []
        for i, cars in enumerate(masks):
            images.append({"id": i, "file_name": f"images/{i:06d}.png", "height": 4, "width": 4})
            for track, r, n in cars:  # n pixels of row r
                m = np.zeros((4, 4), np.uint8)
                m[r, :n] = 1
                rle = mask_utils.encode(np.asfortranarray(m))
                seg = {"size": [4, 4], "counts": rle["counts"].decode("ascii")}
                anns.append({"image_id": i, "segmentation": seg, "track_id": track})
        (cam / "instances.json").write_text(json.dumps({"images": images, "annotations": anns}))

    write(tmp_path / "a", [[(1, 0, 3)], [(2, 1, 4), (3, 2, 1)]])
    write(tmp_path / "b", [[(1, 0, 3)], [(9, 1, 4)]])
    assert car_fraction(tmp_path / "a", "centre") == 8 / 32
    assert changed_fraction(tmp_path / "a", tmp_path / "b", "centre") == 5 / 32
    assert new_car_fraction(tmp_path / "a", tmp_path / "b", "centre") == 4 / 32
    with pytest.raises(SimError, match=r"instances\.json: no such file"):
        car_fraction(tmp_path / "a", "left")


@pytest.mark.parametrize(
    ("extra", "want"),
    [
        ([], {"occupancy": 0.9, "churn": 0.2, "wall_bays": True, "steady_occupancy": True}),
        (
            ["--occupancy", "0.5", "--camera-height", "0.6"],
            {"occupancy": 0.5, "camera_height": 0.6},
        ),
    ],
    ids=["level", "flags-override-the-level"],
)
def test_data_carpark_takes_a_distraction_level(tmp_path, extra, want):
    """``blindkit data carpark --distraction busy`` records the level's settings, flags on top."""
    from blindkit.cli.data_carpark import main

    out = tmp_path / "d"
    argv = ["--out", str(out), "--size", "16", "--floors", "1", "--runs", "D1T1"]
    argv += ["--cameras", "centre", "--spacing", "8", "--quiet", "--distraction", "busy", *extra]
    assert main(argv) == 0
    doc = json.loads((out / "carpark.json").read_text())["data"]
    for key, value in want.items():
        assert doc[key] == value, (key, doc)
