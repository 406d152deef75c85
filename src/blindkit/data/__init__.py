"""Data: sources of images and cut-outs, masks, class sets, overlays and datamodules."""

from blindkit.data.augment import TrainAugmentation
from blindkit.data.class_sets import GROUPS, ClassSet
from blindkit.data.coco import CocoInstances
from blindkit.data.cutouts import CutoutBank
from blindkit.data.datamodule import BlindDataModule
from blindkit.data.errors import (
    AnnotationError,
    BadImageError,
    ClassSetError,
    DataError,
    EmptySplitError,
    MaskError,
    OverlaySetError,
)
from blindkit.data.folders import CutoutFolder, ImageFolder, MaskFolder
from blindkit.data.overlay import Overlay, OverlayOutput
from blindkit.data.overlay_set import OverlaySet, write_overlay_set
from blindkit.data.source import BadSampleLog, HeldOutSplit, Source, SourceIndex
from blindkit.data.synthetic import ShapesSource, SyntheticShapesDataModule, shape_pairs

__all__ = [
    "GROUPS",
    "AnnotationError",
    "BadImageError",
    "BadSampleLog",
    "BlindDataModule",
    "ClassSet",
    "ClassSetError",
    "CocoInstances",
    "CutoutBank",
    "CutoutFolder",
    "DataError",
    "EmptySplitError",
    "HeldOutSplit",
    "ImageFolder",
    "MaskError",
    "MaskFolder",
    "Overlay",
    "OverlayOutput",
    "OverlaySet",
    "OverlaySetError",
    "ShapesSource",
    "Source",
    "SourceIndex",
    "SyntheticShapesDataModule",
    "TrainAugmentation",
    "shape_pairs",
    "write_overlay_set",
]
