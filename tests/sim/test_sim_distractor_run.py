"""The distractor run D1T3 (``D1T3c1r1``): day 1's light and route, every parked car redrawn."""

from __future__ import annotations

import json

import pytest
import torch

from blindkit.sim.carpark import RunSpec, SimError, run_scene
from blindkit.sim.carpark.writer import CarparkData, write_run

D1T3 = RunSpec(1, 3, churn=1.0, route=1)


def _car_keys(scene):
    """What makes a parked car recognisable: bay, body, colour and place in the bay."""
    lo, hi, inst = scene.box_lo, scene.box_hi, scene.box_inst
    keys = set()
    for n in scene.car_uid:
        sel = inst == n
        keys.add((tuple(lo[sel].flatten().tolist()), tuple(hi[sel].flatten().tolist())))
    return keys


def test_spelling_round_trips_and_keeps_the_plain_names():
    assert RunSpec.parse("D1T3c1r1") == D1T3
    assert D1T3.text == "D1T3c1r1" and D1T3.name == "D1T3" and D1T3.route_name == "D1T1"
    plain = RunSpec.parse("D1T2")
    assert (plain.churn, plain.route, plain.text, plain.route_name) == (None, None, "D1T2", "D1T2")
    assert RunSpec.parse("D2T1c0.25").churn == 0.25
    with pytest.raises(SimError, match="D1T3c2"):
        RunSpec.parse("D1T3c2")
    with pytest.raises(SimError, match="D<day>T<trial>"):
        RunSpec.parse("D1T3x")


def test_every_car_differs_from_d1t1_and_the_light_is_day_1s(layout):
    d1t1, d1t3 = run_scene(layout, "D1T1"), run_scene(layout, D1T3)
    d1t2 = run_scene(layout, "D1T2")
    assert not set(d1t1.car_uid.values()) & set(d1t3.car_uid.values())
    assert not set(d1t2.car_uid.values()) & set(d1t3.car_uid.values())
    assert not _car_keys(d1t1) & _car_keys(d1t3)  # no car is the same body in the same place
    assert d1t3.lighting == d1t1.lighting == d1t2.lighting
    assert torch.equal(d1t3.lamp_on, d1t1.lamp_on)
    # The structure is the same: only the cars' boxes differ.
    static = d1t1.box_inst == 0
    assert torch.equal(d1t3.box_lo[d1t3.box_inst == 0], d1t1.box_lo[static])
    # About the day's occupancy (not every bay, as a churn of 1 by perturbation would give).
    assert 0.6 * d1t1.num_cars < d1t3.num_cars < 1.4 * d1t1.num_cars
    assert d1t3.num_cars < 2 * 4 * layout.bays_per_row * 0.95


def test_written_d1t3_is_d1t1s_views_with_other_cars(tmp_path):
    data = CarparkData(size=24, floors=2, spacing=8.0)
    write_run(tmp_path, data, "D1T1", ["centre"], progress=False)
    write_run(tmp_path, data, D1T3.text, ["centre"], progress=False)
    a, b = tmp_path / "D1T1" / "centre", tmp_path / "D1T3" / "centre"
    assert (a / "poses.csv").read_text() == (b / "poses.csv").read_text()  # the same views
    entry = json.loads((tmp_path / "carpark.json").read_text())["runs"]["D1T3"]
    assert entry["churn"] == 1.0 and entry["route"] == "D1T1"
    imgs = sorted((a / "images").iterdir())
    assert any(
        (a / "images" / f.name).read_bytes() != (b / "images" / f.name).read_bytes() for f in imgs
    )


def test_car_free_renders_of_d1t1_and_d1t3_are_identical(layout):
    from blindkit.sim.carpark import (
        DEFAULT_RIG,
        CarparkRenderer,
        TrajectoryConfig,
        camera_batch,
        drive,
    )

    traj = drive(layout, TrajectoryConfig(spacing=4.0), seed=2)
    pick = torch.linspace(0, len(traj) - 1, 6).long()
    views = camera_batch(DEFAULT_RIG[2], traj.rotation, traj.position, traj.level, 32).subset(pick)
    ra, rb = CarparkRenderer(run_scene(layout, "D1T1")), CarparkRenderer(run_scene(layout, D1T3))
    assert torch.equal(
        ra.render(views, cars=False, seed=4).rgb, rb.render(views, cars=False, seed=4).rgb
    )
    full_a, full_b = ra.render(views, seed=4), rb.render(views, seed=4)
    outside = (full_a.class_mask == 0) & (full_b.class_mask == 0)
    assert not torch.equal(full_a.rgb, full_b.rgb)
    assert torch.equal(full_a.rgb * outside, full_b.rgb * outside)  # only the cars differ
