"""Export a blind network for deployment: ONNX or TorchScript, the encoder or the whole model.

* ``part="encoder"``: ``image -> latent``, :class:`~blindkit.models.LatentEncoder`, the
  concatenated quantised latent ``e`` of shape ``(B, 2D, H/4, W/4)`` that downstream heads
  (a robot's localiser) read.
* ``part="full"``: ``image -> reconstruction``, :class:`Reconstructor`, ``D(E(x))`` clamped
  to ``[0, 1]``: mask-free removal in one graph.

Both run in eval mode with ``update=False``, so the EMA codebook update and its
data-dependent branches are never traced: the exported graph is encode, nearest-code
search (``argmin``), lookup, decode. The input is ``image``: ``(B, 3, H, W)`` float32 in
``[0, 1]``, H and W multiples of 8; batch, height and width are dynamic axes. ONNX uses
the TorchScript-based exporter (``dynamo=False``; the dynamo exporter needs ``onnxscript``)
at a fixed opset, :data:`ONNX_OPSET`. The network's config and the part are stored in the
file (ONNX ``metadata_props``; TorchScript extra file ``blindkit.json``).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Literal

import torch
from torch import Tensor, nn

from blindkit.models.vqvae2 import VQVAE2, LatentEncoder

__all__ = [
    "ONNX_OPSET",
    "ExportError",
    "ExportFormat",
    "ExportPart",
    "Reconstructor",
    "export_model",
    "export_module",
]

ONNX_OPSET = 17
ExportFormat = Literal["onnx", "torchscript"]
ExportPart = Literal["encoder", "full"]


class ExportError(RuntimeError):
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


def _metadata(net: VQVAE2, part: ExportPart) -> dict[str, str]:
    return {
        "blindkit_part": part,
        "blindkit_net_config": json.dumps(net.config, sort_keys=True),
        "blindkit_input": "image: (B, 3, H, W) float32 in [0, 1], H and W multiples of 8",
        "blindkit_output": (
            f"latent: (B, {net.latent_channels}, H/4, W/4)"
            if part == "encoder"
            else "reconstruction: (B, 3, H, W) in [0, 1]"
        ),
    }


def export_model(
    net: VQVAE2,
    out: str | Path,
    format: ExportFormat = "onnx",
    part: ExportPart = "encoder",
    example_size: int = 64,
    opset: int = ONNX_OPSET,
) -> Path:
    """Trace ``net`` and write it to ``out``.

    Args:
        net: the network (put in eval mode; its weights are not changed).
        out: the output file (parent folders are created).
        format: ``"onnx"`` or ``"torchscript"``.
        part: ``"encoder"`` (x -> e) or ``"full"`` (x -> reconstruction).
        example_size: side of the example input used for tracing (a multiple of 8).
        opset: ONNX opset.

    Returns:
        The written path.

    Raises:
        ExportError: an unknown format or part, or the exporter failed.
    """
    if example_size % 8:
        raise ExportError(f"example_size must be a multiple of 8, got {example_size}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    module = export_module(net.eval(), part)
    device = next(net.parameters()).device
    example = torch.rand(1, net.in_channels, example_size, example_size, device=device)
    meta = _metadata(net, part)
    output_name = "latent" if part == "encoder" else "reconstruction"
    try:
        with torch.no_grad(), warnings.catch_warnings():
            # Shape checks in VQVAE2 are Python ifs: traced as constants, which is what we
            # want (the graph accepts any batch and any H, W multiple of 8).
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            warnings.simplefilter("ignore", DeprecationWarning)
            if format == "onnx":
                _export_onnx(module, example, out, output_name, opset, meta)
            elif format == "torchscript":
                traced = torch.jit.trace(module, example, check_trace=False)
                torch.jit.save(traced, str(out), _extra_files={"blindkit.json": json.dumps(meta)})
            else:
                raise ExportError(f"format must be 'onnx' or 'torchscript', got {format!r}")
    except ExportError:
        raise
    except Exception as exc:
        raise ExportError(
            f"exporting the {part} to {out} as {format} failed: {type(exc).__name__}: {exc}"
        ) from exc
    return out


def _export_onnx(
    module: nn.Module,
    example: Tensor,
    out: Path,
    output_name: str,
    opset: int,
    meta: dict[str, str],
) -> None:
    import onnx

    in_axes = {0: "batch", 2: "height", 3: "width"}
    out_axes = {0: "batch", 2: "out_height", 3: "out_width"}
    torch.onnx.export(
        module,
        (example,),
        str(out),
        dynamo=False,
        opset_version=opset,
        input_names=["image"],
        output_names=[output_name],
        dynamic_axes={"image": in_axes, output_name: out_axes},
    )
    model = onnx.load(str(out))
    for key, value in meta.items():
        prop = model.metadata_props.add()
        prop.key, prop.value = key, value
    onnx.save(model, str(out))
