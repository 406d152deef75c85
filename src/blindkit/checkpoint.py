"""Load networks from blindkit checkpoints, safely (``torch.load(weights_only=True)``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from blindkit.models.vqvae2 import VQVAE2

__all__ = ["NET_CONFIG_KEY", "CheckpointError", "load_checkpoint", "load_vqvae", "net_config"]

#: Top-level checkpoint key holding the :class:`VQVAE2` constructor arguments. Checkpoints
#: written before it existed hold them as the ``net_config`` hyper-parameter instead.
NET_CONFIG_KEY = "blindkit_net_config"


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, or not of the expected kind; names the file."""


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a Lightning checkpoint with ``weights_only=True``.

    Raises:
        CheckpointError: the file is missing or cannot be read safely.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:
        raise CheckpointError(
            f"cannot read checkpoint {path}: {type(exc).__name__}: {exc}"
        ) from exc
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
        raise CheckpointError(f"{path} is not a Lightning checkpoint (no 'state_dict')")
    return ckpt


def net_config(ckpt: dict[str, Any], path: str | Path) -> dict[str, Any]:
    """The :class:`VQVAE2` constructor arguments saved in a checkpoint.

    ``ckpt`` is what :func:`load_checkpoint` read: its ``blindkit_net_config`` entry, or the
    ``net_config`` hyper-parameter of checkpoints written before that entry existed.

    Raises:
        CheckpointError: neither is there.
    """
    config = ckpt.get(NET_CONFIG_KEY)
    if config is None:
        config = (ckpt.get("hyper_parameters") or {}).get("net_config")
    if not isinstance(config, dict):
        raise CheckpointError(
            f"{path} has no network sizes ('{NET_CONFIG_KEY}'); was it written by a blindkit "
            "VQ task?"
        )
    return config


def load_vqvae(
    path: str | Path, map_location: str | torch.device = "cpu", prefix: str = "net."
) -> VQVAE2:
    """Rebuild the :class:`VQVAE2` of a ``VQVAETask``/``BlindTask`` checkpoint, in eval mode.

    Args:
        path: the ``.ckpt`` file.
        map_location: device for the tensors.
        prefix: state-dict prefix of the network inside the task.

    Raises:
        CheckpointError: the checkpoint has no ``net_config`` hyperparameter or its weights
            do not fit.
    """
    ckpt = load_checkpoint(path, map_location)
    config = net_config(ckpt, path)
    net = VQVAE2(**config)
    state = {k[len(prefix) :]: v for k, v in ckpt["state_dict"].items() if k.startswith(prefix)}
    try:
        net.load_state_dict(state)
    except RuntimeError as exc:
        raise CheckpointError(f"{path}: weights do not fit VQVAE2({config}): {exc}") from exc
    return net.eval()
