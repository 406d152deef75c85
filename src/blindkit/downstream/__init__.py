"""Downstream tasks on frozen (blind) encoders: pose regression and the PoseNet baseline.

Subclass :class:`DownstreamTask` and register it (``@register("downstream_task", name)``)
to add your own task; see ``docs/extending.md`` (a task and its datamodule).
"""

from blindkit.downstream.augment import PoseAugmentation
from blindkit.downstream.base import DownstreamTask, load_encoder, probe_channels
from blindkit.downstream.data import (
    LatentFrames,
    PoseDataError,
    PoseDataModule,
    PoseFrames,
    encode_dataset,
    read_poses,
    storey_heights,
)
from blindkit.downstream.heads import PoseHead, ResidualPoseHead, ResNetBackbone
from blindkit.downstream.losses import HomoscedasticPoseLoss
from blindkit.downstream.metrics import PoseErrorMetric, PoseErrors, median, pose_errors
from blindkit.downstream.plot import plot_trajectories
from blindkit.downstream.pose_tasks import PoseBatch, PoseNetTask, PoseRegressionTask

__all__ = [
    "DownstreamTask",
    "HomoscedasticPoseLoss",
    "LatentFrames",
    "PoseAugmentation",
    "PoseBatch",
    "PoseDataError",
    "PoseDataModule",
    "PoseErrorMetric",
    "PoseErrors",
    "PoseFrames",
    "PoseHead",
    "PoseNetTask",
    "PoseRegressionTask",
    "ResNetBackbone",
    "ResidualPoseHead",
    "encode_dataset",
    "load_encoder",
    "median",
    "plot_trajectories",
    "pose_errors",
    "probe_channels",
    "read_poses",
    "storey_heights",
]
