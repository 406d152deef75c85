"""The sizes of ``blindkit experiment carpark``: :class:`Preset` and the named :data:`PRESETS`.

The presets' values live in ``blindkit/experiments/presets/carpark.yaml``, one setting a line,
so a change of size reads as a one-line diff; :func:`~blindkit.experiments.presets.load_presets`
checks them against :class:`Preset` (a wrong key or type names the file, preset and key).
"""

from __future__ import annotations

from dataclasses import dataclass

from blindkit.experiments.presets import PresetError, load_presets

__all__ = ["PRESETS", "RIG_CAMERAS", "Preset"]


#: The pose heads a preset can put on the frozen encoders (:attr:`Preset.head`).
HEADS = ("conv", "residual")
#: The simulated vehicle's cameras (``blindkit.sim.carpark.camera.DEFAULT_RIG``); ``centre``
#: is the wide one (100 degrees against the front pair's 50).
RIG_CAMERAS = ("left", "right", "centre")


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
        cameras: the cameras of the cross-run tables (II, II-b, III and the car sensitivity),
            comma-separated (:attr:`camera_list`; a string, as the preset reader of
            :mod:`blindkit.experiments.presets` reads fixed-length tuples only).
        crossfloor: run Table I (the cross-floor data and its models).
        reference: add the reference row (the non-blind encoder + head trained and tested
            on frames with every car inpainted from its true mask,
            :mod:`blindkit.experiments.carpark_reference`).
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
    cameras: str = ",".join(RIG_CAMERAS)
    crossfloor: bool = True
    reference: bool = True

    def __post_init__(self) -> None:
        if self.head not in HEADS:
            raise PresetError(
                f"preset {self.name}: head must be one of {', '.join(HEADS)}, got {self.head!r}"
            )
        if self.seeds < 1:
            raise PresetError(f"preset {self.name}: seeds must be >= 1, got {self.seeds}")
        cams = self.camera_list
        if not cams or any(c not in RIG_CAMERAS for c in cams) or len(set(cams)) != len(cams):
            raise PresetError(
                f"preset {self.name}: cameras must be distinct names from "
                f"{', '.join(RIG_CAMERAS)}, got {self.cameras!r}"
            )

    @property
    def camera_list(self) -> tuple[str, ...]:
        """:attr:`cameras` as a tuple, in the rig's order (``left``, ``right``, ``centre``)."""
        names = [c.strip() for c in self.cameras.split(",") if c.strip()]
        return tuple(sorted(names, key=lambda c: RIG_CAMERAS.index(c) if c in RIG_CAMERAS else 99))


#: The named presets (``small``, ``fast``, ``paper``, ``smoke``, ``smoke_fast``), read from ``presets/carpark.yaml``.
PRESETS: dict[str, Preset] = load_presets(Preset, "carpark.yaml")
