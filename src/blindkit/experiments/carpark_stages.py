"""Stages of ``blindkit experiment carpark``: data, encoders, pose models, predictions.

Each stage is a function of a :class:`Preset` (the sizes of a protocol) and a seed.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Protocol

import lightning.pytorch as pl
import torch
from torch import Tensor, nn
from torch.utils.data import DataLoader, Dataset

from blindkit.data.overlay_set import OverlaySet
from blindkit.downstream import (
    LatentFrames,
    PoseAugmentation,
    PoseFrames,
    PoseHead,
    PoseNetTask,
    PoseRegressionTask,
    ResidualPoseHead,
    ResNetBackbone,
    storey_heights,
)
from blindkit.downstream.metrics import pose_errors
from blindkit.engine import build_trainer
from blindkit.experiments.carpark_presets import RIG_CAMERAS, Preset
from blindkit.models.vqvae2 import VQVAE2
from blindkit.sim.carpark.scene import RunSpec
from blindkit.sim.carpark.writer import CarparkData, write_pretrain, write_preview, write_run
from blindkit.tasks import BlindTask, VQVAETask

__all__ = [
    "CAMERAS",
    "RUNS",
    "RUN_SPECS",
    "DataChange",
    "InMemoryPairs",
    "Preset",
    "car_sensitivity",
    "fit_head",
    "fit_pose",
    "fit_posenet",
    "log_stage",
    "make_data",
    "pose_change",
    "predict",
    "train_encoder",
]

#: The runs of the experiment. D1T3 isolates the distractor: D1T1's very views (its route and
#: sensor noise) and day 1's light and structure, with every parked car redrawn (``D1T3c1r1``),
#: beside D1T1 (a few cars changed) and D2T1 (other cars and other light).
RUN_SPECS: dict[str, RunSpec] = {
    "D1T1": RunSpec(1, 1),
    "D1T2": RunSpec(1, 2),
    "D1T3": RunSpec(1, 3, churn=1.0, route=1),
    "D2T1": RunSpec(2, 1),
}
RUNS = tuple(RUN_SPECS)
CAMERAS = RIG_CAMERAS


def log_stage(msg: str, t0: float) -> None:
    """Print a progress line with the time since ``t0``."""
    print(f"[carpark {time.perf_counter() - t0:7.1f}s] {msg}", flush=True)


def _trainer(p: Preset, **kw: Any) -> pl.Trainer:
    """The stages' Trainer, built by :func:`blindkit.engine.build_trainer` like every other."""
    section = {
        "accelerator": p.accelerator,
        "devices": 1,
        "precision": p.precision,
        "logger": False,
        "enable_checkpointing": False,
        "enable_progress_bar": False,
        "enable_model_summary": False,
        "num_sanity_val_steps": 0,
        **kw,
    }
    return build_trainer([{"trainer": section}])


# --------------------------------------------------------------------------- data
class DataChange(Protocol):
    """What changes the rendered data (``blindkit.sim.carpark.distraction.Distraction``)."""

    def apply(self, data: CarparkData) -> CarparkData:
        """The rendering options with the change applied."""
        ...


def make_data(
    out: Path,
    p: Preset,
    seed: int,
    missing_only: bool = False,
    distraction: DataChange | None = None,
) -> list[str]:
    """Render the cross-floor and cross-run runs and the pretraining split.

    Args:
        out: the experiment's folder (data under ``out/data``).
        p: the preset (its cameras; no cross-floor data without ``p.crossfloor``).
        seed: the data's seed.
        missing_only: render only the runs (and pretraining split) not yet in ``out``.
        distraction: a level of distraction applied to every run and the pretraining split
            (``None``: the simulator's defaults, today's data).

    Returns:
        What was rendered (``crossfloor/D1T3``, ``pretrain``, ...).
    """
    base = CarparkData(size=p.size, floors=p.floors, seed=seed)
    if distraction is not None:
        base = distraction.apply(base)
    floor_data = replace(base, spacing=p.floor_spacing)
    run_data = replace(base, spacing=p.run_spacing, floor_cues=True)
    roots = {
        "floor": out / "data" / "crossfloor",
        "run": out / "data" / "crossrun",
        "pretrain": out / "data",
    }
    kinds: list[tuple[str, CarparkData, list[str], list[int] | None]] = [
        ("run", run_data, list(p.camera_list), None)
    ]
    if p.crossfloor:
        kinds.insert(0, ("floor", floor_data, ["centre"], [1, 2]))
    done: list[str] = []
    for spec in RUN_SPECS.values():
        for kind, data, cams, floors in kinds:
            if missing_only and (roots[kind] / spec.name).is_dir():
                continue
            write_run(roots[kind], data, spec, cams, only_floors=floors)
            done.append(f"{roots[kind].name}/{spec.name}")
    if not (missing_only and (roots["pretrain"] / "pretrain" / "manifest.json").is_file()):
        write_pretrain(roots["pretrain"], base, p.pretrain_pairs, p.pretrain_days)
        done.append("pretrain")
    if done:
        write_preview(out / "preview.png", floor_data, [s.text for s in RUN_SPECS.values()])
    return done


class InMemoryPairs(Dataset[dict[str, Tensor]]):
    """An overlay set (x_c, x_c', M) held in memory as 8-bit tensors."""

    def __init__(self, root: Path) -> None:
        ds = OverlaySet(root)
        items = [ds[i] for i in range(len(ds))]
        self.x = {
            k: torch.stack([(it[k] * 255).round().byte() for it in items])
            for k in ("image", "overlay", "overlay_mask")
        }

    def __len__(self) -> int:
        return len(self.x["image"])

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        return {k: v[i].float() / 255 for k, v in self.x.items()}


# --------------------------------------------------------------------------- encoders
def train_encoder(
    blind: bool, pairs: Dataset[dict[str, Tensor]], p: Preset, seed: int, path: Path
) -> Path:
    """Train the car-blind (or non-blind) VQ-VAE-2 on the pairs; save a checkpoint."""
    pl.seed_everything(seed, workers=True, verbose=False)
    net = VQVAE2(
        channels=p.vq_channels,
        res_channels=p.vq_res_channels,
        embed_dim=p.vq_embed_dim,
        num_codes=p.vq_codes,
    )
    task = BlindTask(net=net, grid_size=0) if blind else VQVAETask(net=net, grid_size=0)
    g = torch.Generator().manual_seed(seed)
    loader = DataLoader(pairs, batch_size=p.vq_batch, shuffle=True, generator=g, drop_last=True)
    trainer = _trainer(p, max_steps=p.vq_steps, limit_val_batches=0)
    trainer.fit(task, loader)
    path.parent.mkdir(parents=True, exist_ok=True)
    trainer.save_checkpoint(path, weights_only=False)  # full, as fit leaves it (no log line)
    return path


# --------------------------------------------------------------------------- pose models
def fit_pose(
    task: PoseRegressionTask, train: Dataset[Any], epochs: int, p: Preset, seed: int
) -> PoseRegressionTask:
    """Train ``task`` for ``epochs`` on ``train`` (frames or latents) with the preset's trainer.

    The translation normalisation (and, for a head with storey logits, each storey's mean
    height) comes from ``train``; the loader is shuffled with ``seed``.
    """
    items = train.items if isinstance(train, LatentFrames) else train.poses  # type: ignore[attr-defined]
    t = items["translation"]
    task.set_translation_stats(t.mean(0), t.std(0))
    if task.storeys and task.storey_anchor:
        task.set_storey_heights(storey_heights(items["floor"], t, task.storeys))
    g = torch.Generator().manual_seed(seed)
    loader = DataLoader(
        train,
        batch_size=p.pose_batch,
        shuffle=True,
        generator=g,
        drop_last=len(train) > p.pose_batch,  # type: ignore[arg-type]
    )
    _trainer(p, max_epochs=epochs, limit_val_batches=0).fit(task, loader)
    return task.eval()


def _augment(p: Preset) -> PoseAugmentation | None:
    return PoseAugmentation() if p.pose_augment else None


def fit_posenet(
    train: PoseFrames, epochs: int, p: Preset, seed: int, storeys: int = 0
) -> PoseRegressionTask:
    """PoseNet from scratch on the training frames (``storeys``: the storey term's logits)."""
    pl.seed_everything(seed, workers=True, verbose=False)
    task = PoseNetTask(
        ResNetBackbone(widths=p.posenet_widths),
        hidden=p.posenet_hidden,
        lr=p.pose_lr,
        lr_step=max(1, epochs // 3),
        augment=_augment(p),
        storeys=storeys,
        storey_weight=p.storey_weight,
    )
    return fit_pose(task, train, epochs, p, seed)


def fit_head(
    ckpt: Path,
    train: LatentFrames | PoseFrames,
    epochs: int,
    p: Preset,
    seed: int,
    storeys: int = 0,
) -> PoseRegressionTask:
    """A pose head on the frozen encoder of ``ckpt``.

    On cached latents (``LatentFrames``), or on the frames themselves (``PoseFrames``), which
    the preset's augmentation warps before the frozen encoder sees them.
    """
    pl.seed_everything(seed, workers=True, verbose=False)
    head: nn.Module
    if p.head == "residual":
        widths = (p.head_channels, 2 * p.head_channels)
        head = ResidualPoseHead(2 * p.vq_embed_dim, widths, hidden=p.head_hidden, storeys=storeys)
    else:
        head = PoseHead(
            2 * p.vq_embed_dim, channels=p.head_channels, hidden=p.head_hidden, storeys=storeys
        )
    images = isinstance(train, PoseFrames)
    task = PoseRegressionTask(
        str(ckpt),
        head,
        lr=p.pose_lr,
        lr_step=max(1, epochs // 3),
        augment=_augment(p) if images else None,
        storey_weight=p.storey_weight,
    )
    return fit_pose(task, train, epochs, p, seed)


@torch.no_grad()
def predict(
    task: PoseRegressionTask, data: Dataset[Any], batch_size: int = 64
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """``(pred_t, pred_q, true_t, true_q, floor)`` over ``data`` (images or latents)."""
    task.eval()
    out: list[tuple[Tensor, ...]] = []
    for b in DataLoader(data, batch_size=batch_size):
        t, q = task.predict_pose(b)
        out.append((t, q, b["translation"], b["quaternion"], b["floor"]))
    pt, pq, tt, tq, fl = (torch.cat(x) for x in zip(*out, strict=True))
    return pt, pq, tt, tq, fl


def car_sensitivity(task: PoseRegressionTask, a: Dataset[Any], b: Dataset[Any]) -> dict[str, float]:
    """How far the predicted pose moves when only the cars change.

    ``a`` and ``b`` are the same views rendered with two car draws (e.g. D1T1 and D1T3, which
    drives D1T1's route with every car redrawn), frame for frame; the figures are the median
    distance between the two predictions of each frame (metres, 6-DoF and 2-D) and the
    median angle between them (degrees). A model that ignores the cars scores exactly 0.

    Raises:
        ValueError: the two data sets do not hold the same views.
    """
    pa, qa, ta, _, _ = predict(task, a)
    pb, qb, tb, _, _ = predict(task, b)
    return pose_change((pa, qa, ta), (pb, qb, tb))


def pose_change(
    a: tuple[Tensor, Tensor, Tensor], b: tuple[Tensor, Tensor, Tensor]
) -> dict[str, float]:
    """:func:`car_sensitivity` from predictions ``(pred_t, pred_q, true_t)`` of the two draws."""
    (pa, qa, ta), (pb, qb, tb) = a, b
    if ta.shape != tb.shape or not torch.equal(ta, tb):
        raise ValueError("car sensitivity needs the same views under two car draws")
    summ = pose_errors(pa, qa, pb, qb).summary()
    return {k: summ[k] for k in ("median_t", "median_t2d", "median_rot")}
