from __future__ import annotations

from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch

from blindkit.batch import validate_blind_batch
from blindkit.data import (
    BlindDataModule,
    CocoInstances,
    CutoutFolder,
    HeldOutSplit,
    ImageFolder,
    MaskFolder,
    Overlay,
    TrainAugmentation,
)
from blindkit.data.class_sets import Car, ClassSet
from blindkit.data.datasets import fit_size
from blindkit.data.errors import DataError
from blindkit.models import VQVAE2
from blindkit.tasks import BlindTask


def _coco(root: Path) -> CocoInstances:
    return CocoInstances(
        str(root / "annotations.json"), str(root / "images"), min_area=0, min_visibility=0
    )


def _dm(root: Path, **kw) -> BlindDataModule:
    kw.setdefault("held_out", HeldOutSplit(0.0))
    kw.setdefault("overlay", Overlay(seed=0))
    return BlindDataModule([_coco(root)], Car(), image_size=32, batch_size=2, **kw)


def test_batches_follow_the_contract(coco_dir: Path) -> None:
    dm = _dm(coco_dir, natural_ratio=1.0)
    dm.setup("fit")
    assert len(dm.train_set) == 3 and len(dm.banks["train"]) == 3
    batch = next(iter(dm.train_dataloader()))
    assert set(batch) == {"image", "index", "natural", "natural_mask"}
    out = dm.on_after_batch_transfer(batch, 0)
    validate_blind_batch(out)
    assert "index" not in out and out["boxes"].shape == (2, 2, 4)
    assert out["natural"].shape == (2, 3, 32, 32) and set(
        out["natural_mask"].unique().tolist()
    ) <= {0.0, 1.0}
    diff = (out["overlay"] - out["image"]).abs().amax(1, keepdim=True)
    assert torch.all(diff[out["overlay_mask"] == 0] == 0) and out["overlay_mask"].sum() > 0


@pytest.mark.filterwarnings("ignore:the held-out split has no cut-outs")
def test_held_out_images_never_reach_training(coco_dir: Path) -> None:
    split = HeldOutSplit(0.5, seed=1)
    dm = _dm(coco_dir, held_out=split)
    dm.setup("fit")
    held = {r.key for _, r in dm.val_split.backgrounds + dm.val_split.naturals}
    assert held and all(split(k) for k in held)
    train_keys = {r.key for _, r in dm.train_set.items}
    train_keys |= {rec["image"] for rec in dm.banks["train"].records}
    assert not train_keys & held
    assert {r.key for _, r in dm.val_set.items} <= held
    keep = _dm(coco_dir, held_out=split, exclude_held_out=False)
    keep.setup("fit")
    assert len(keep.train_set) == 3


def test_held_out_keys_file(coco_dir: Path, tmp_path: Path) -> None:
    keys = tmp_path / "held.txt"
    keys.write_text("000000000002.png\n000000000001.png\n")
    dm = _dm(coco_dir, held_out=HeldOutSplit(keys_file=str(keys)))
    dm.setup("fit")
    assert sorted(r.key for _, r in dm.val_split.backgrounds) == ["000000000002.png"]
    assert sorted(r.key for _, r in dm.val_split.naturals) == ["000000000001.png"]
    with pytest.raises(DataError, match="held-out keys file not found"):
        HeldOutSplit(keys_file=str(tmp_path / "none.txt"))


def test_validation_overlays_are_fixed(coco_dir: Path) -> None:
    dm = _dm(coco_dir, held_out=HeldOutSplit(0.6, seed=0))
    dm.setup("fit")
    assert len(dm.val_set) > 0
    first = [dm.compose(dict(b), train=False)[0]["overlay"] for b in dm.val_dataloader()]
    again = [dm.compose(dict(b), train=False)[0]["overlay"] for b in dm.val_dataloader()]
    assert all(torch.equal(a, b) for a, b in zip(first, again, strict=True))
    b = next(iter(dm.train_dataloader()))
    t1, t2 = dm.compose(dict(b), train=True)[0], dm.compose(dict(b), train=True)[0]
    assert torch.equal(t1["overlay_mask"], t2["overlay_mask"])  # a function of (seed, index)...
    later = dict(b, index=b["index"] + len(dm.train_set))  # ...the same images an epoch later
    t3 = dm.compose(later, train=True)[0]
    assert not torch.equal(t1["overlay_mask"], t3["overlay_mask"])  # fresh every epoch


def test_fit_size_letterbox_and_resize() -> None:
    img = torch.rand(3, 20, 40)
    mask = (torch.rand(1, 20, 40) > 0.5).float()
    lb = fit_size(img, (32, 32), "letterbox", pad_value=0.25)
    assert (
        lb.shape == (3, 32, 32) and torch.all(lb[:, :8] == 0.25) and torch.all(lb[:, 24:] == 0.25)
    )
    lm = fit_size(mask, (32, 32), "letterbox", mask=True)
    assert set(lm.unique().tolist()) <= {0.0, 1.0} and lm[:, :8].sum() == 0
    rs = fit_size(mask, (16, 48), "resize", mask=True)
    assert rs.shape == (1, 16, 48) and set(rs.unique().tolist()) <= {0.0, 1.0}


def test_augmentation_moves_masks_with_images() -> None:
    torch.manual_seed(0)
    aug = TrainAugmentation(hflip=1.0, rotation=20, p_affine=1.0, p_color=0.0)
    mask = torch.zeros(4, 1, 32, 32)
    mask[:, :, 4:14, 2:12] = 1
    image = mask.expand(4, 3, 32, 32).clone()
    out, m = aug(image, mask)
    assert m is not None and set(m.unique().tolist()) <= {0.0, 1.0}
    agree = ((out[:, :1] > 0.5) == (m > 0.5)).float().mean()
    assert agree > 0.98 and not torch.equal(m, mask)


def test_all_source_kinds_together(mask_dir: Path, cutout_dir: Path, image_dir: Path) -> None:
    dm = BlindDataModule(
        sources=[
            MaskFolder(str(mask_dir / "img"), str(mask_dir / "mask")),
            CutoutFolder(str(cutout_dir)),
            ImageFolder(str(image_dir), name="bg"),
        ],
        class_set=ClassSet(names=["eye_g", "car"]),
        image_size=32,
        batch_size=4,
        held_out=HeldOutSplit(0.0),
        background_sources=["bg"],
        natural_ratio=0.5,
    )
    dm.setup("fit")
    assert len(dm.train_set) == 6  # only the folder's images are backgrounds
    assert sorted(set(dm.banks["train"].class_names)) == ["car", "eye_g"]
    out = dm.on_after_batch_transfer(next(iter(dm.train_dataloader())), 0)
    validate_blind_batch(out)
    assert out["natural"].shape[0] == 2
    with pytest.raises(DataError, match="background_sources names 'nope'"):
        BlindDataModule(
            [CutoutFolder(str(cutout_dir))], ClassSet(names=["car"]), background_sources=["nope"]
        ).setup()


def test_fit_runs_with_blind_task(coco_dir: Path, tiny_net_kwargs) -> None:
    dm = _dm(coco_dir, natural_ratio=0.5, num_workers=0)
    task = BlindTask(VQVAE2(**tiny_net_kwargs), grid_size=0)
    trainer = pl.Trainer(
        fast_dev_run=2,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    trainer.fit(task, datamodule=dm)
    assert trainer.state.finished


def test_constructor_checks(coco_dir: Path) -> None:
    with pytest.raises(ValueError, match="divisible by 8"):
        BlindDataModule([_coco(coco_dir)], Car(), image_size=30)
    with pytest.raises(ValueError, match="at least one source"):
        BlindDataModule([], Car())
