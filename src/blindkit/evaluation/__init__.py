"""Evaluation, removal and export of blind networks.

* :func:`evaluate`: blindness measured against mask-given inpainting (the paper's Table IV
  protocol), latent leakage, a linear probe and codebook health; ``metrics.json`` +
  ``report.md`` + grids. The figures are ``torchmetrics.Metric`` s (:class:`RegionMetrics`,
  :class:`MaskedPSNR`, :class:`LatentLeakage`, :class:`ProbeFeatures`).
* :func:`remove_objects`: mask-free removal, ``x -> D(E(x))`` for image files.
* :func:`export_model`: the encoder or the whole autoencoder as ONNX, a ``torch.export``
  program (``.pt2``) or TorchScript.
"""

from blindkit.evaluation.baselines import IdentityRestorer, OpenCVInpainter, Restorer
from blindkit.evaluation.codebook import CodebookCounter, perplexity
from blindkit.evaluation.export import ExportError, Reconstructor, export_model, export_module
from blindkit.evaluation.leakage import LatentLeakage, grid_mask, latent_leakage
from blindkit.evaluation.metrics import (
    DATA_RANGE,
    PSNR_CAP_DB,
    MaskedPSNR,
    RegionMetrics,
    per_image_l1,
    per_image_mse,
    psnr_from_mse,
    region_metrics,
)
from blindkit.evaluation.probe import (
    ProbeFeatures,
    ProbeResult,
    probe_features,
    train_linear_probe,
    wilson_interval,
)
from blindkit.evaluation.removal import RemovalError, decode_without_mask
from blindkit.evaluation.removal_batch import remove_objects
from blindkit.evaluation.report import render_report, save_class_grid, write_report
from blindkit.evaluation.runner import evaluate, machine_description
from blindkit.evaluation.schema import METRICS_SCHEMA, SchemaError, validate
from blindkit.evaluation.sources import EvaluationError
from blindkit.evaluation.spatial_probe import (
    SpatialProbe,
    SpatialProbeLatents,
    SpatialProbeResult,
    train_spatial_probe,
)

__all__ = [
    "DATA_RANGE",
    "METRICS_SCHEMA",
    "PSNR_CAP_DB",
    "CodebookCounter",
    "EvaluationError",
    "ExportError",
    "IdentityRestorer",
    "LatentLeakage",
    "MaskedPSNR",
    "OpenCVInpainter",
    "ProbeFeatures",
    "ProbeResult",
    "Reconstructor",
    "RegionMetrics",
    "RemovalError",
    "Restorer",
    "SchemaError",
    "SpatialProbe",
    "SpatialProbeLatents",
    "SpatialProbeResult",
    "decode_without_mask",
    "evaluate",
    "export_model",
    "export_module",
    "grid_mask",
    "latent_leakage",
    "machine_description",
    "per_image_l1",
    "per_image_mse",
    "perplexity",
    "probe_features",
    "psnr_from_mse",
    "region_metrics",
    "remove_objects",
    "render_report",
    "save_class_grid",
    "train_linear_probe",
    "train_spatial_probe",
    "validate",
    "wilson_interval",
    "write_report",
]
