"""Data: sources of images and cut-outs, masks, class sets, overlays and datamodules."""

from blindkit.data.synthetic import SyntheticShapes, SyntheticShapesDataModule

__all__ = ["SyntheticShapes", "SyntheticShapesDataModule"]
