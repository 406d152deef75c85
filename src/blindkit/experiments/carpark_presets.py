"""The sizes of ``blindkit experiment carpark``: :class:`Preset` and the named :data:`PRESETS`.

The presets' values live in ``blindkit/experiments/presets/carpark.yaml``, one setting a line,
so a change of size reads as a one-line diff; :func:`~blindkit.experiments.presets.load_presets`
checks them against :class:`Preset` (a wrong key or type names the file, preset and key).
"""

from __future__ import annotations

from dataclasses import dataclass

from blindkit.experiments.presets import load_presets

__all__ = ["PRESETS", "Preset"]


#: The pose heads a preset can put on the frozen encoders (:attr:`Preset.head`).
HEADS = ("conv", "residual")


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
        head_channels: pose-head convolution channels (``residual``: of its first stage; the
            second has twice as many).
        head_hidden: pose-head fully connected width.
        head_epochs_floor: head epochs, Table I.
        head_epochs_run: head epochs, Tables II/III.
        posenet_widths: PoseNet's four stage widths.
        posenet_hidden: PoseNet's regressor width.
        posenet_epochs_floor: PoseNet epochs, Table I.
        posenet_epochs_run: PoseNet epochs, Tables II/III.
        pose_batch: batch size of every pose model.
        pose_lr: Adam learning rate of every pose model.
        precision: Lightning precision of every training, or ``auto`` (see
            :mod:`blindkit.precision`: bf16-mixed where the hardware has bf16, else 32-true).
        accelerator: Lightning accelerator.
        threads: torch CPU threads (``None``: torch's default).
        floors: storeys of the simulated car park.
        seeds: training seeds (``seed``, ``seed + 1``, ...): encoders and pose models are
            retrained with each on the same data, and every cell is reported as mean and
            standard deviation over them.
        pose_augment: train every pose model (PoseNet and the heads, which then encode the
            warped frames on the fly) with :class:`~blindkit.downstream.PoseAugmentation`.
        storey_weight: weight of the storey term of the Tables II/III pose models (0: none,
            the paper's models; see :class:`~blindkit.downstream.PoseRegressionTask`).
        head: the heads on the frozen encoders: ``conv`` (:class:`~blindkit.downstream.PoseHead`,
            two convolutions) or ``residual`` (:class:`~blindkit.downstream.ResidualPoseHead`,
            two residual stages and global pooling).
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
    pose_augment: bool = False
    storey_weight: float = 0.0
    head: str = "conv"

    def __post_init__(self) -> None:
        if self.head not in HEADS:
            raise ValueError(
                f"preset {self.name}: head must be one of {', '.join(HEADS)}, got {self.head!r}"
            )
        if self.seeds < 1:
            raise ValueError(f"preset {self.name}: seeds must be >= 1, got {self.seeds}")


#: The named presets (``small``, ``paper``, ``smoke``), read from ``presets/carpark.yaml``.
PRESETS: dict[str, Preset] = load_presets(Preset, "carpark.yaml")
