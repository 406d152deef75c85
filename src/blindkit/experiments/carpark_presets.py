"""The sizes of ``blindkit experiment carpark``: :class:`Preset` and the named :data:`PRESETS`.

Every preset is written with keywords, one setting a line, so a change of size reads as a
one-line diff.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PRESETS", "Preset"]


@dataclass(frozen=True)
class Preset:
    """Sizes of one protocol (see :data:`PRESETS`).

    Args:
        name: the preset's name (printed in the report).
        size: image side in pixels.
        floor_spacing: metres between frames of the cross-floor data (Table I).
        run_spacing: metres between frames of the cross-run data (Tables II/III).
        pretrain_pairs: Siamese pairs of the encoders' pretraining split.
        pretrain_days: days that split is drawn from.
        vq_channels: VQ-VAE-2 hidden channels.
        vq_res_channels: VQ-VAE-2 residual-block channels.
        vq_embed_dim: code dimension (the latent has twice as many channels: top + bottom).
        vq_codes: codebook size.
        vq_steps: encoder training steps.
        vq_batch: encoder batch size.
        head_channels: pose-head convolution channels.
        head_hidden: pose-head fully connected width.
        head_epochs_floor: head epochs, Table I.
        head_epochs_run: head epochs, Tables II/III.
        posenet_widths: PoseNet's four stage widths.
        posenet_hidden: PoseNet's regressor width.
        posenet_epochs_floor: PoseNet epochs, Table I.
        posenet_epochs_run: PoseNet epochs, Tables II/III.
        pose_batch: batch size of every pose model.
        pose_lr: Adam learning rate of every pose model.
        precision: Lightning precision of every training.
        accelerator: Lightning accelerator.
        threads: torch CPU threads (``None``: torch's default).
        floors: storeys of the simulated car park.
        seeds: training seeds (``seed``, ``seed + 1``, ...): encoders and pose models are
            retrained with each on the same data, and every cell is reported as mean and
            standard deviation over them.
    """

    name: str
    size: int
    floor_spacing: float
    run_spacing: float
    pretrain_pairs: int
    pretrain_days: int
    vq_channels: int
    vq_res_channels: int
    vq_embed_dim: int
    vq_codes: int
    vq_steps: int
    vq_batch: int
    head_channels: int
    head_hidden: int
    head_epochs_floor: int
    head_epochs_run: int
    posenet_widths: tuple[int, int, int, int]
    posenet_hidden: int
    posenet_epochs_floor: int
    posenet_epochs_run: int
    pose_batch: int
    pose_lr: float
    precision: str
    accelerator: str
    threads: int | None
    floors: int = 6
    seeds: int = 1

    def __post_init__(self) -> None:
        if self.seeds < 1:
            raise ValueError(f"preset {self.name}: seeds must be >= 1, got {self.seeds}")


PRESETS: dict[str, Preset] = {
    # A 2-core CPU in under 30 minutes (one seed): 64 px, a frame every metre, short trainings.
    "small": Preset(
        name="small",
        size=64,
        floor_spacing=0.5,
        run_spacing=1.0,
        pretrain_pairs=2400,
        pretrain_days=4,
        vq_channels=64,
        vq_res_channels=32,
        vq_embed_dim=32,
        vq_codes=256,
        vq_steps=900,
        vq_batch=16,
        head_channels=64,
        head_hidden=256,
        head_epochs_floor=100,
        head_epochs_run=40,
        posenet_widths=(16, 32, 64, 128),
        posenet_hidden=256,
        posenet_epochs_floor=100,
        posenet_epochs_run=25,
        pose_batch=32,
        pose_lr=3e-4,
        precision="bf16-mixed",
        accelerator="cpu",
        threads=1,
    ),
    # The full protocol for a GPU: 128 px, 2500-4000 frames per camera and run, the paper's
    # 100 (Table I) and 500 (Tables II/III) epochs at lr 1e-4.
    "paper": Preset(
        name="paper",
        size=128,
        floor_spacing=0.1,
        run_spacing=0.25,
        pretrain_pairs=40000,
        pretrain_days=12,
        vq_channels=128,
        vq_res_channels=32,
        vq_embed_dim=64,
        vq_codes=512,
        vq_steps=30000,
        vq_batch=64,
        head_channels=128,
        head_hidden=1024,
        head_epochs_floor=100,
        head_epochs_run=500,
        posenet_widths=(64, 128, 256, 512),
        posenet_hidden=2048,
        posenet_epochs_floor=100,
        posenet_epochs_run=500,
        pose_batch=64,
        pose_lr=1e-4,
        precision="bf16-mixed",
        accelerator="auto",
        threads=None,
    ),
    # A seconds-long run of every stage, for the tests.
    "smoke": Preset(
        name="smoke",
        size=32,
        floor_spacing=4.0,
        run_spacing=6.0,
        pretrain_pairs=48,
        pretrain_days=2,
        vq_channels=16,
        vq_res_channels=8,
        vq_embed_dim=8,
        vq_codes=32,
        vq_steps=4,
        vq_batch=8,
        head_channels=16,
        head_hidden=32,
        head_epochs_floor=2,
        head_epochs_run=2,
        posenet_widths=(8, 8, 16, 16),
        posenet_hidden=32,
        posenet_epochs_floor=1,
        posenet_epochs_run=1,
        pose_batch=16,
        pose_lr=1e-3,
        precision="32-true",
        accelerator="cpu",
        threads=1,
        floors=3,
    ),
}
