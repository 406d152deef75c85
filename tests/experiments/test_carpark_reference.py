"""The car-park experiment's reference row, its measured fractions, and the ``fast`` preset.

The reference row is the non-blind encoder + head on frames with every car inpainted (Telea)
from the true masks: those frames may differ from the rendered ones only inside the masks.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, replace
from pathlib import Path

import pytest
import torch

from blindkit.downstream import PoseFrames
from blindkit.experiments.carpark_fractions import frame_fractions
from blindkit.experiments.carpark_presets import PRESETS, PresetError
from blindkit.experiments.carpark_reference import ReferenceError, car_masks, telea_frames
from blindkit.experiments.carpark_stages import RUNS, make_data
from blindkit.sim.carpark.distraction import level

#: sha256 of the tiny render below (every PNG, names and bytes), computed on 2026-12-24 from
#: the code before issue 26 touched ``make_data``: the defaults must render it bit for bit.
TINY_RENDER = "c3da7ec89a9128cb596afbfdb42d6f197649cb3c33302e5b345afc9d70a6ca03"
TINY = replace(PRESETS["smoke"], floor_spacing=8.0, run_spacing=12.0, pretrain_pairs=8, floors=3)


def _digest(out: Path) -> tuple[int, str]:
    h = hashlib.sha256()
    files = sorted((out / "data").rglob("*.png"))
    for f in files:
        h.update(str(f.relative_to(out)).encode())
        h.update(f.read_bytes())
    return len(files), h.hexdigest()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("cp_default")
    make_data(out, TINY, 3)
    torch.set_num_threads(old)
    return out


def test_default_render_is_bit_identical_to_before_issue_26(tiny: Path) -> None:
    assert _digest(tiny) == (513, TINY_RENDER)


def test_todays_level_renders_the_defaults(tiny: Path, tmp_path: Path) -> None:
    one = replace(TINY, cameras="centre", crossfloor=False)
    make_data(tmp_path, one, 3, distraction=level("today"))
    for run in RUNS:
        for f in sorted((tmp_path / "data" / "crossrun" / run / "centre" / "images").iterdir()):
            same = tiny / "data" / "crossrun" / run / "centre" / "images" / f.name
            assert f.read_bytes() == same.read_bytes(), f
    assert not (tmp_path / "data" / "crossfloor").exists()  # no Table I data
    assert not (tmp_path / "data" / "crossrun" / "D1T1" / "left").exists()


def test_reference_frames_differ_only_inside_the_car_masks(tiny: Path) -> None:
    frames = PoseFrames(tiny / "data" / "crossrun", "D1T1/centre")
    masks = car_masks(frames)
    assert masks.sum() > 0
    out = telea_frames(frames, masks)
    x = torch.stack([frames[i]["image"] for i in range(len(frames))])
    y = torch.stack([out[i]["image"] for i in range(len(out))])
    d = (x - y).abs().amax(1, keepdim=True)
    assert torch.equal(d * (1 - masks), torch.zeros_like(d))  # 8-bit PNGs round-trip exactly
    assert (d * masks).sum() / masks.sum() > 0.02  # the cars are painted over
    assert torch.equal(frames[0]["image"], x[0]) and out.sequence.endswith("(Telea)")
    assert torch.equal(telea_frames(frames)[0]["image"], y[0])  # masks computed when not given


def test_fractions_are_the_masks_share(tiny: Path) -> None:
    root = tiny / "data" / "crossrun"
    fr = frame_fractions(root, ["centre"])
    for run, v in fr["car"]["centre"].items():
        want = float(car_masks(PoseFrames(root, f"{run}/centre")).mean())
        assert v == pytest.approx(want, abs=1e-5), run
    a = car_masks(PoseFrames(root, "D1T1/centre")) > 0
    b = car_masks(PoseFrames(root, "D1T3/centre")) > 0
    changed = fr["changed"]["centre"]["D1T1/D1T3"]
    assert float((a ^ b).float().mean()) <= changed + 1e-5 <= float((a | b).float().mean()) + 2e-5
    assert 0 <= fr["new"]["centre"]["D1T2/D1T1"] <= fr["car"]["centre"]["D1T1"]


def test_unreadable_masks_name_the_file(tiny: Path, tmp_path: Path) -> None:
    frames = PoseFrames(tiny / "data" / "crossrun", "D1T1/centre")
    broken = replace_folder(frames, tmp_path)
    with pytest.raises(ReferenceError, match=r"instances.json: cannot read the car masks"):
        car_masks(broken)


def replace_folder(frames: PoseFrames, folder: Path) -> PoseFrames:
    """``frames`` pointing at an empty folder (no ``instances.json``)."""
    other = PoseFrames.__new__(PoseFrames)
    other.__dict__.update(frames.__dict__)
    other.folder = folder
    return other


def test_fast_preset_one_camera_the_cross_run_protocol_and_small_kept() -> None:
    fast, small = PRESETS["fast"], PRESETS["small"]
    assert fast.camera_list == ("centre",) and not fast.crossfloor and fast.reference
    assert small.camera_list == ("left", "right", "centre") and small.crossfloor
    # Everything else is small's, so its centre-camera cells are small's (docs/localisation.md);
    # halving the pose epochs cost PoseNet 1.8 m on D1T1.
    same = {k: v for k, v in asdict(small).items() if k not in ("name", "cameras", "crossfloor")}
    assert {k for k, v in same.items() if asdict(fast)[k] != v} == set()
    smoke = PRESETS["smoke_fast"]
    assert smoke.camera_list == ("centre",) and not smoke.crossfloor and smoke.reference
    with pytest.raises(PresetError, match="preset small: cameras must be distinct names"):
        replace(small, cameras="centre,top")
    with pytest.raises(PresetError, match="cameras"):
        replace(small, cameras="")
    assert isinstance(PresetError("x"), ValueError)
