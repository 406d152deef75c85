from __future__ import annotations

import pytest
import torch

from blindkit.downstream import PoseDataError, PoseDataModule, PoseFrames, read_poses


def test_floors_filter_and_statistics(tiny_data):
    all_frames = PoseFrames(tiny_data, "D1T1/centre")
    one = PoseFrames(tiny_data, "D1T1/centre", floors=[1])
    assert 0 < len(one) < len(all_frames)
    assert set(one.poses["floor"].tolist()) == {1}
    item = one[0]
    assert item["image"].shape == (3, 32, 32) and item["quaternion"].shape == (4,)
    dm = PoseDataModule(str(tiny_data), train=["D1T1/centre"], val=["D2T1/centre"], eval_floors=[0])
    dm.setup()
    mean, _std = dm.pose_statistics()
    assert torch.allclose(mean, all_frames.poses["translation"].mean(0))
    assert set(dm.val_set.poses["floor"].tolist()) == {0}
    batch = next(iter(dm.val_dataloader()))
    assert batch["image"].shape[1:] == (3, 32, 32)


def test_bad_input_names_the_file(tiny_data, tmp_path):
    with pytest.raises(PoseDataError, match="no such sequence"):
        PoseFrames(tiny_data, "D9T9/centre")
    with pytest.raises(PoseDataError, match="no frames on floors"):
        PoseFrames(tiny_data, "D1T1/centre", floors=[7])
    bad = tmp_path / "poses.csv"
    bad.write_text("frame,x,y\n1,2,3\n")
    with pytest.raises(PoseDataError, match="header must be"):
        read_poses(bad)
    bad.write_text("frame,floor,x,y,z,qw,qx,qy,qz\n0,0,1,2,3,1,0,0,zero\n")
    with pytest.raises(PoseDataError, match="line 2"):
        read_poses(bad)
