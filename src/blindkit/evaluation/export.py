"""Export a blind network for deployment: ONNX, a ``torch.export`` program or TorchScript.

* ``part="encoder"``: ``image -> latent``, :class:`~blindkit.models.LatentEncoder`, the
  concatenated quantised latent ``e`` of shape ``(B, 2D, H/4, W/4)`` that downstream heads
  (a robot's localiser) read.
* ``part="full"``: ``image -> reconstruction``, :class:`Reconstructor`, ``D(E(x))`` clamped
  to ``[0, 1]``: mask-free removal in one graph.

Both run in eval mode with ``update=False``, so the EMA codebook update and its
data-dependent branches are never traced: the exported graph is encode, nearest-code
search (``argmin``), lookup, decode. The input is ``image``: ``(B, C, H, W)`` float32 in
``[0, 1]``, C the network's ``in_channels`` (3 for RGB), H and W multiples of 8; batch,
height and width are dynamic (``torch.export`` dimensions ``batch``, ``8*h8``, ``8*w8``).

Formats:

* ``"onnx"``: the ``torch.export``-based exporter (``torch.onnx.export(..., dynamo=True)``,
  needs ``onnxscript``: ``pip install "blindkit[onnx]"``) at :data:`ONNX_OPSET` or a chosen
  opset in :data:`ONNX_OPSETS`; one self-contained file.
* ``"pt2"``: a ``torch.export`` program (``torch.export.save``); load it with
  ``torch.export.load(path).module()``, no blindkit needed.
* ``"torchscript"``: ``torch.jit.trace``, kept for existing users; torch 2.13 deprecates
  TorchScript, prefer ``pt2``.

The network's config, the part and the real input and output shapes
(:func:`export_metadata`) are stored in the file (ONNX ``metadata_props``; extra file
``blindkit.json`` of ``pt2`` and TorchScript archives). The file is serialised in memory and
written through :func:`blindkit.files.write_bytes` (a temporary file renamed over ``out``),
so a failed export, a full disk or a kill never leaves a broken or half-replaced file, and
any name the OS takes works.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

import torch
from torch import Tensor, nn

from blindkit.errors import BlindkitError
from blindkit.files import check_new, shown, write_bytes
from blindkit.models.vqvae2 import VQVAE2, LatentEncoder

__all__ = [
    "EXPORT_FORMATS",
    "ONNX_OPSET",
    "ONNX_OPSETS",
    "ExportError",
    "ExportFormat",
    "ExportPart",
    "Reconstructor",
    "dynamic_shapes",
    "export_metadata",
    "export_model",
    "export_module",
    "export_program",
]

#: Default ONNX opset: the lowest the ``torch.export``-based exporter implements.
ONNX_OPSET = 18
#: Opsets ``blindkit export`` accepts (the exporter writes 18 and up; ONNX Runtime 1.17+).
ONNX_OPSETS = (18, 23)
ExportFormat = Literal["onnx", "pt2", "torchscript"]
EXPORT_FORMATS: tuple[str, ...] = ("onnx", "pt2", "torchscript")
ExportPart = Literal["encoder", "full"]


class ExportError(BlindkitError, RuntimeError):
    """Export failed or was asked for something unsupported; names the file and the part."""


class Reconstructor(nn.Module):
    """``x -> D(E(x))`` clamped to ``[0, 1]``, eval mode, codebooks never updated."""

    def __init__(self, net: VQVAE2) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: Tensor) -> Tensor:
        recon, _ = self.net(x, update=False)
        return recon.clamp(0.0, 1.0)


def export_module(net: VQVAE2, part: ExportPart) -> nn.Module:
    """The module that is traced for ``part``, in eval mode (a view on ``net``, no copy)."""
    modules: dict[str, type[nn.Module]] = {"encoder": LatentEncoder, "full": Reconstructor}
    if part not in modules:
        raise ExportError(f"part must be 'encoder' or 'full', got {part!r}")
    return modules[part](net).eval()


def dynamic_shapes() -> dict[str, dict[int, Any]]:
    """``torch.export`` dynamic shapes of the input ``x``: any batch, sides multiples of 8."""
    dim = torch.export.Dim
    batch = dim("batch", min=1)
    h8, w8 = dim("h8", min=1), dim("w8", min=1)
    return {"x": {0: batch, 2: 8 * h8, 3: 8 * w8}}


def export_metadata(net: VQVAE2, part: ExportPart) -> dict[str, str]:
    """What an exported file says of itself: the part, the net config, input and output shapes.

    The shapes carry the network's own channel count (``(B, 1, H, W)`` for a grey model).
    """
    chans = net.in_channels
    return {
        "blindkit_part": part,
        "blindkit_net_config": json.dumps(net.config, sort_keys=True),
        "blindkit_input": f"image: (B, {chans}, H, W) float32 in [0, 1], H and W multiples of 8",
        "blindkit_output": (
            f"latent: (B, {net.latent_channels}, H/4, W/4)"
            if part == "encoder"
            else f"reconstruction: (B, {chans}, H, W) in [0, 1]"
        ),
    }


def _first_line(exc: BaseException) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return f"{type(exc).__name__}: {lines[0]}" if lines else type(exc).__name__


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """The exporters' warnings and log lines (deprecations, "torchvision is not installed")."""
    loggers = [logging.getLogger(n) for n in ("torch.onnx", "torch.export", "onnxscript")]
    levels = [lg.level for lg in loggers]
    try:
        for lg in loggers:
            lg.setLevel(logging.ERROR)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def export_program(net: VQVAE2, part: ExportPart, example: Tensor) -> torch.export.ExportedProgram:
    """``torch.export`` of ``part`` with dynamic batch and sides (:func:`dynamic_shapes`).

    ``example`` must have a batch of at least 2 (a batch of 1 would be specialised).
    """
    module = export_module(net.eval(), part)
    with torch.no_grad():
        return torch.export.export(module, (example,), dynamic_shapes=dynamic_shapes())


def export_model(
    net: VQVAE2,
    out: str | Path,
    format: ExportFormat = "onnx",
    part: ExportPart = "encoder",
    example_size: int = 64,
    opset: int = ONNX_OPSET,
    overwrite: bool = True,
) -> Path:
    """Trace ``net`` and write it to ``out``.

    Args:
        net: the network (put in eval mode; its weights are not changed).
        out: the output file, any name the OS takes (parent folders are created; an existing
            file is replaced, with ``overwrite``, only when the new one is complete).
        format: ``"onnx"``, ``"pt2"`` or ``"torchscript"``.
        part: ``"encoder"`` (x -> e) or ``"full"`` (x -> reconstruction).
        example_size: side of the example input used for tracing (a multiple of 8).
        opset: ONNX opset, in :data:`ONNX_OPSETS`.
        overwrite: replace an existing ``out`` (``blindkit export`` passes ``--overwrite``).

    Returns:
        The written path.

    Raises:
        ExportError: an unknown format or part, a bad opset or example size, or the exporter
            failed (one line; the exporter's own error is chained).
        blindkit.files.FileError: ``out`` exists (without ``overwrite``) or cannot be
            written (names it and the OS's reason).
    """
    if example_size % 8:
        raise ExportError(f"example_size must be a multiple of 8, got {example_size}")
    if format not in EXPORT_FORMATS:
        raise ExportError(f"format must be one of {', '.join(EXPORT_FORMATS)}, got {format!r}")
    if format == "onnx" and not ONNX_OPSETS[0] <= opset <= ONNX_OPSETS[1]:
        raise ExportError(
            f"opset must be between {ONNX_OPSETS[0]} and {ONNX_OPSETS[1]}, got {opset}"
        )
    module = export_module(net.eval(), part)  # also checks part
    out = Path(out)
    check_new(out, overwrite)  # before the work of tracing
    device = next(net.parameters()).device
    example = torch.rand(2, net.in_channels, example_size, example_size, device=device)
    meta = export_metadata(net, part)
    output_name = "latent" if part == "encoder" else "reconstruction"
    buf = io.BytesIO()
    try:
        with torch.no_grad(), _quiet():
            if format == "onnx":
                _export_onnx(net, part, example, buf, output_name, opset, meta)
            elif format == "pt2":
                program = export_program(net, part, example)
                torch.export.save(program, buf, extra_files={"blindkit.json": json.dumps(meta)})
            else:
                traced = torch.jit.trace(module, example, check_trace=False)
                torch.jit.save(traced, buf, _extra_files={"blindkit.json": json.dumps(meta)})
    except ExportError:
        raise
    except Exception as exc:
        raise ExportError(
            f"exporting the {part} to {shown(out)} as {format} failed: {_first_line(exc)}"
        ) from exc
    return write_bytes(out, buf.getvalue(), overwrite=overwrite)


def _export_onnx(
    net: VQVAE2,
    part: ExportPart,
    example: Tensor,
    out: io.BytesIO,
    output_name: str,
    opset: int,
    meta: dict[str, str],
) -> None:
    try:
        import onnx
        import onnxscript  # noqa: F401  (the exporter needs it; say so in one line)
    except ImportError as exc:
        raise ExportError(f"ONNX export needs {exc.name}: pip install 'blindkit[onnx]'") from None
    program = torch.onnx.export(
        export_module(net, part),
        (example,),
        dynamo=True,
        opset_version=opset,
        input_names=["image"],
        output_names=[output_name],
        dynamic_shapes=dynamic_shapes(),
        verbose=False,
    )
    if program is None:  # only the TorchScript-based path returns None
        raise ExportError("torch.onnx.export returned no program")
    model = program.model_proto
    written = [o.version for o in model.opset_import if o.domain in ("", "ai.onnx")]
    if written and written[0] != opset:  # the exporter converts down from 18 at most
        raise ExportError(f"the exporter could not write opset {opset} (it wrote {written[0]})")
    for key, value in meta.items():
        prop = model.metadata_props.add()
        prop.key, prop.value = key, value
    onnx.save(model, out)
