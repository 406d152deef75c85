"""The place-recognition plugin: recall@k, the loss, the pairs, and training on a frozen encoder."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import pytest
import torch
from blindkit_placerec import (
    PlaceDataModule,
    PlaceRecognitionTask,
    PooledLatent,
    place_info_nce,
    recall_at_k,
)

from blindkit.downstream import DownstreamTask, PoseDataError
from blindkit.registry import REGISTRY

SEQS = dict(train=["D1T1/centre", "D1T2/centre"], database="D1T1/centre", queries=["D2T1/centre"])


def test_registered_by_the_entry_point() -> None:
    entry = {e.name: e for e in REGISTRY.list("downstream_task")}["place-recognition"]
    assert entry.obj is PlaceRecognitionTask and issubclass(entry.obj, DownstreamTask)
    assert entry.origin.startswith("plugin:placerec")
    assert REGISTRY.get("datamodule", "carpark-places") is PlaceDataModule


def test_recall_at_k_counts_hits_within_radius_on_the_same_floor() -> None:
    db = torch.eye(4)
    db_pos = torch.tensor([[0.0, 0, 0], [10, 0, 0], [20, 0, 0], [30, 0, 0]])
    # query 0 looks like db 1 but stands at db 0; query 1 looks like db 2 and stands there;
    # query 2 stands at db 3 but on another floor; query 3 has no database frame nearby.
    q = torch.stack([0.9 * db[1] + 0.1 * db[0], db[2], db[3], db[0]])
    q_pos = torch.tensor([[0.5, 0, 0], [20.0, 1, 0], [30, 0, 0], [100, 0, 0]])
    res = recall_at_k(q, db, q_pos, db_pos, torch.tensor([0, 0, 1, 0]), torch.zeros(4), 2.0, (1, 2))
    assert res.queries == 2 and res.skipped == 2
    assert res.recall == {1: 0.5, 2: 1.0}
    with pytest.raises(ValueError, match="do not overlap"):
        recall_at_k(q, db, q_pos + 1000, db_pos, torch.zeros(4), torch.zeros(4), 2.0)
    with pytest.raises(ValueError, match="k >= 1"):
        recall_at_k(q, db, q_pos, db_pos, torch.zeros(4), torch.zeros(4), 2.0, (0,))


def test_info_nce_rewards_matching_pairs_and_ignores_same_place_negatives() -> None:
    g = torch.Generator().manual_seed(0)
    a = torch.nn.functional.normalize(torch.randn(8, 16, generator=g), dim=1)
    pos = torch.arange(8.0)[:, None] * torch.tensor([[10.0, 0, 0]])
    floor = torch.zeros(8, dtype=torch.long)
    aligned = place_info_nce(a, a, pos, floor, 2.0)
    shuffled = place_info_nce(a, a.roll(1, 0), pos, floor, 2.0)
    assert float(aligned) < 0.1 < math.log(8) - 1 < float(shuffled)
    # Items 0 and 1 at the same place: neither is a negative of the other.
    near = pos.clone()
    near[1] = near[0]
    b = a.clone()
    b[1] = a[0]  # a perfect "confusion" that must not be punished
    assert float(place_info_nce(a, b, near, floor, 2.0)) < float(
        place_info_nce(a, b, pos, floor, 2.0)
    )


def test_pairs_cross_runs_within_radius(carpark_root: Path) -> None:
    dm = PlaceDataModule(str(carpark_root), pair_radius=3.0, batch_size=4, **SEQS)  # type: ignore[arg-type]
    dm.setup()
    assert dm.train_set is not None and len(dm.train_set) > 20
    for a, i, b, j in dm.train_set.pairs:
        assert a != b
        sa, sb = dm.train_set.sequences[a], dm.train_set.sequences[b]
        assert float((sa.translation[i] - sb.translation[j]).norm()) <= 3.0
    item = dm.train_set[0]
    assert item["image"].shape == item["positive_image"].shape == (3, 32, 32)
    roles = torch.stack([dm.eval_set[i]["role"] for i in range(len(dm.eval_set))])  # type: ignore[index, arg-type]
    assert set(roles.tolist()) == {0, 1}


def test_bad_data_is_named(carpark_root: Path) -> None:
    with pytest.raises(ValueError, match="at least two training sequences"):
        PlaceDataModule(str(carpark_root), ["D1T1/centre"], "D1T1/centre", ["D2T1/centre"])
    dm = PlaceDataModule(
        str(carpark_root), ["D1T1/centre", "D9T9/centre"], "D1T1/centre", ["D2T1/centre"]
    )
    with pytest.raises(PoseDataError, match="D9T9"):
        dm.setup()
    far = PlaceDataModule(str(carpark_root), pair_radius=1e-6, **SEQS)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="raise pair_radius"):
        far.setup()


class _Losses(pl.Callback):
    def __init__(self) -> None:
        self.losses: list[float] = []

    def on_train_batch_end(
        self, trainer: Any, module: Any, outputs: Any, batch: Any, idx: int
    ) -> None:
        self.losses.append(float(outputs["loss"]))


def test_trains_on_a_frozen_checkpoint_and_reports_recall(
    carpark_root: Path, encoder_ckpt: Path, tiny_trainer: Any
) -> None:
    torch.manual_seed(0)
    task = PlaceRecognitionTask(
        str(encoder_ckpt),
        descriptor_dim=16,
        image_size=32,
        positive_radius=3.0,
        lr=3e-3,
        cache_latents=True,
    )
    before = {k: v.clone() for k, v in task.encoder.state_dict().items()}
    dm = PlaceDataModule(str(carpark_root), pair_radius=3.0, batch_size=16, **SEQS)  # type: ignore[arg-type]
    losses = _Losses()
    trainer = tiny_trainer(max_steps=400, callbacks=[losses], check_val_every_n_epoch=1000)
    trainer.fit(task, dm)
    first, last = sum(losses.losses[:3]) / 3, sum(losses.losses[-3:]) / 3
    # The head learns by a margin. With every seed shifted by 0-7 (tools/seedshift.py,
    # 2026-12-23), last / first was 0.13, 0.47, 0.70, 0.11, 0.002, 0.48, 0.07 and 0.02 after
    # 400 steps. Some encoders' latents are slow to separate: after the 80 steps this test
    # took before, three of six shifted draws had not left chance (0.89, 0.88, 0.99 where
    # < 0.75 was asked), and after 200 steps shift 2 was still at 0.94.
    assert last < 0.8 * first, [round(v, 2) for v in losses.losses]
    assert all(torch.equal(before[k], v) for k, v in task.encoder.state_dict().items())  # frozen
    metrics = trainer.validate(task, dm, verbose=False)[0]
    assert 0.0 <= metrics["val/recall@1"] <= metrics["val/recall@5"] <= 1.0
    assert metrics["val/queries"] > 10
    assert "latent" in dm.train_set[0]  # type: ignore[index]  # the latents were cached


def test_pooled_latent_baseline_needs_no_training(
    carpark_root: Path, encoder_ckpt: Path, tiny_trainer: Any
) -> None:
    task = PlaceRecognitionTask(str(encoder_ckpt), head=PooledLatent(pool=2), positive_radius=3.0)
    dm = PlaceDataModule(str(carpark_root), pair_radius=3.0, **SEQS)  # type: ignore[arg-type]
    metrics = tiny_trainer().validate(task, dm, verbose=False)[0]
    assert task.last_result is not None and task.last_result.queries == metrics["val/queries"]
    assert set(task.last_result.recall) == {1, 5}
