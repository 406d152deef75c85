"""Load networks from blindkit checkpoints, safely (``torch.load(weights_only=True)``).

Every problem with a checkpoint is one :class:`CheckpointError` line naming the file and,
where there is one, the key: a missing or unreadable file, a file the safe loader refuses
(the callable it holds and where, :mod:`blindkit.checkpoint_scan`; never torch's advice to
load it unsafely), a ``state_dict`` or ``hyper_parameters`` that is not a mapping, network
sizes of the wrong type or range, a training size outside :data:`TRAIN_SIZE_RANGE`, weights
that do not fit the sizes, and NaN or infinite weights.
"""

from __future__ import annotations

import inspect
import math
import warnings
import weakref
from pathlib import Path
from typing import Any

import torch

from blindkit.checkpoint_scan import refusal_reason
from blindkit.errors import BlindkitError
from blindkit.files import os_reason, shown
from blindkit.models.vqvae2 import VQVAE2

__all__ = [
    "NET_CONFIG_KEY",
    "TRAIN_SIZE_KEY",
    "TRAIN_SIZE_RANGE",
    "CheckpointError",
    "check_net_config",
    "load_checkpoint",
    "load_vqvae",
    "net_config",
    "source_of",
    "train_size",
    "vqvae_from_checkpoint",
]

#: Top-level checkpoint key holding the :class:`VQVAE2` constructor arguments. Checkpoints
#: written before it existed hold them as the ``net_config`` hyper-parameter instead.
NET_CONFIG_KEY = "blindkit_net_config"

#: Top-level checkpoint key holding ``[height, width]`` of the images the network was
#: trained on (the last training batch's). Checkpoints written before it existed lack it.
TRAIN_SIZE_KEY = "blindkit_train_size"

#: Sides a training size may claim: the VQ-VAE-2's top level downsamples 8x (8 px at least);
#: ``blindkit remove --size`` takes at most 8192, which already needs gigabytes.
TRAIN_SIZE_RANGE = (8, 8192)

_CODEBOOK_INITS = ("kmeans", "sample", "random")
_SOURCES: weakref.WeakKeyDictionary[VQVAE2, str] = weakref.WeakKeyDictionary()
_LISTED = 3


class CheckpointError(BlindkitError, ValueError):
    """A checkpoint is missing, unreadable, or not of the expected kind; names the file."""


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a Lightning checkpoint with ``weights_only=True``.

    Raises:
        CheckpointError: the file is missing, cannot be read safely, or is not a mapping with
            a ``state_dict`` mapping.
    """
    path = Path(path)
    try:
        is_file, exists, is_dir = path.is_file(), path.exists(), path.is_dir()
    except (OSError, ValueError) as exc:  # a name too long, a NUL byte
        raise CheckpointError(f"cannot read checkpoint {shown(path)}: {os_reason(exc)}") from None
    if not is_file:
        what = (
            "is a folder, not a checkpoint"
            if is_dir
            else "is not a regular file (a device or a pipe)"
            if exists
            else "does not exist"
        )
        raise CheckpointError(f"checkpoint {shown(path)} {what}")
    try:
        with warnings.catch_warnings():  # "weights_only Unpickler might not support ..."
            warnings.simplefilter("ignore")
            ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint {shown(path)}: {os_reason(exc)}") from None
    except Exception as exc:
        reason = refusal_reason(exc, path)
        raise CheckpointError(f"cannot read checkpoint {shown(path)}: {reason}") from None
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
        raise CheckpointError(f"{path} is not a Lightning checkpoint (no 'state_dict')")
    if not isinstance(ckpt["state_dict"], dict):
        raise CheckpointError(
            f"{path}: 'state_dict' must be a mapping of tensors, got "
            f"{type(ckpt['state_dict']).__name__}"
        )
    hparams = ckpt.get("hyper_parameters")
    if hparams is not None and not isinstance(hparams, dict):
        raise CheckpointError(
            f"{path}: 'hyper_parameters' must be a mapping, got {type(hparams).__name__}"
        )
    return ckpt


def net_config(ckpt: dict[str, Any], path: str | Path) -> dict[str, Any]:
    """The :class:`VQVAE2` constructor arguments saved in a checkpoint.

    ``ckpt`` is what :func:`load_checkpoint` read: its ``blindkit_net_config`` entry, or the
    ``net_config`` hyper-parameter of checkpoints written before that entry existed.

    Raises:
        CheckpointError: neither is there, or it is not a mapping.
    """
    key = NET_CONFIG_KEY
    config = ckpt.get(NET_CONFIG_KEY)
    if config is None:
        key = "hyper_parameters.net_config"
        config = (ckpt.get("hyper_parameters") or {}).get("net_config")
    if config is None:
        raise CheckpointError(
            f"{path} has no network sizes ('{NET_CONFIG_KEY}'); was it written by a blindkit "
            "VQ task?"
        )
    if not isinstance(config, dict):
        raise CheckpointError(f"{path}: '{key}' must be a mapping, got {type(config).__name__}")
    return config


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_net_config(config: dict[str, Any], path: str | Path, key: str = NET_CONFIG_KEY) -> None:
    """Check saved :class:`VQVAE2` arguments: known names, types and ranges.

    Args:
        config: the saved constructor arguments.
        path: the checkpoint, for the message.
        key: where ``config`` was found, for the message.

    Raises:
        CheckpointError: names the first bad key, what it holds and what was expected.
    """
    known = [p for p in inspect.signature(VQVAE2.__init__).parameters if p != "self"]
    for name, value in config.items():
        where = f"{path}: {key}.{name}"
        if name not in known:
            raise CheckpointError(
                f"{path}: unknown key {name!r} in {key} (VQVAE2 takes {', '.join(known)})"
            )
        if name in ("in_channels", "channels", "res_channels", "embed_dim"):
            if not _is_int(value) or value < 1:
                raise CheckpointError(f"{where} must be a positive int, got {value!r}")
        elif name == "res_blocks":
            if not _is_int(value) or value < 0:
                raise CheckpointError(f"{where} must be an int >= 0, got {value!r}")
        elif name == "num_codes":
            pair = isinstance(value, list) and len(value) == 2
            if not (_is_int(value) and value >= 1) and not (
                pair and all(_is_int(c) and c >= 1 for c in value)
            ):
                raise CheckpointError(
                    f"{where} must be a positive int or [top, bottom], got {value!r}"
                )
        elif name == "decay":
            if not _is_real(value) or not 0.0 < value < 1.0:
                raise CheckpointError(f"{where} must be a number in (0, 1), got {value!r}")
        elif name in ("beta", "dead_code_threshold"):
            if not _is_real(value) or value < 0:
                raise CheckpointError(f"{where} must be a number >= 0, got {value!r}")
        elif name == "codebook_init" and value not in _CODEBOOK_INITS:
            raise CheckpointError(
                f"{where} must be one of {', '.join(_CODEBOOK_INITS)}, got {value!r}"
            )


def listed(items: list[str], most: int = _LISTED) -> str:
    """``"a, b, c and 4 more"``: at most ``most`` items of a list for a one-line message."""
    more = len(items) - most
    return ", ".join(items[:most]) + (f" and {more} more" if more > 0 else "")


def weight_mismatch(
    expected: dict[str, tuple[int, ...]],
    found: dict[str, tuple[int, ...]],
    names: bool = True,
    labels: tuple[str, str] = ("file", "sizes say"),
) -> list[str]:
    """What keeps weights of shapes ``found`` from loading into a module of shapes ``expected``.

    Args:
        expected: parameter and buffer shapes of the module, by state-dict key.
        found: the shapes in the checkpoint.
        names: also report missing and unexpected keys (not only shape differences).
        labels: how the message names ``found`` and ``expected``.

    Returns:
        Message parts (``"2 of another shape: ..."``, ``"1 missing: ..."``, ...); empty if
        the weights fit.
    """
    other = [
        f"{k} ({labels[0]} {list(found[k])}, {labels[1]} {list(s)})"
        for k, s in expected.items()
        if k in found and tuple(found[k]) != s
    ]
    parts = [f"{len(other)} of another shape: {listed(other)}"] if other else []
    if names:
        missing = [k for k in expected if k not in found]
        unexpected = [k for k in found if k not in expected]
        if missing:
            parts.append(f"{len(missing)} missing: {listed(missing)}")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected: {listed(unexpected)}")
    return parts


def _check_weights(state: dict[str, Any], config: dict[str, Any], path: Path) -> None:
    """Names, shapes and values of the network's weights, before any memory is allocated."""
    for name, value in state.items():
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(
                f"{path}: state_dict entry {name!r} is a {type(value).__name__}, not a tensor"
            )
    with torch.device("meta"):  # sizes only: no memory, whatever the saved sizes say
        own = VQVAE2(**config).state_dict()
    shapes = {k: tuple(v.shape) for k, v in own.items()}
    parts = weight_mismatch(shapes, {k: tuple(v.shape) for k, v in state.items()})
    if parts:
        raise CheckpointError(
            f"{path}: the weights do not fit its network sizes ({'; '.join(parts)})"
        )
    for name, value in state.items():
        if own[name].is_floating_point() and not value.is_floating_point():
            raise CheckpointError(
                f"{path}: weight {name!r} is {value.dtype}, not a floating-point tensor"
            )
    for name, value in state.items():
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            kind = "NaN" if bool(torch.isnan(value).any()) else "infinite"
            raise CheckpointError(
                f"{path}: weight {name!r} holds {kind} values (the training diverged); use an "
                "earlier checkpoint"
            )


def train_size(ckpt: dict[str, Any], path: str | Path) -> tuple[int, int] | None:
    """The ``(height, width)`` a checkpoint's network was trained at, ``None`` if not saved.

    ``ckpt`` is what :func:`load_checkpoint` read; checkpoints written before
    :data:`TRAIN_SIZE_KEY` existed give ``None``.

    Raises:
        CheckpointError: the entry is there but is not two ints in :data:`TRAIN_SIZE_RANGE`.
    """
    value = ckpt.get(TRAIN_SIZE_KEY)
    if value is None:
        return None
    low, high = TRAIN_SIZE_RANGE
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 2
        or not all(_is_int(v) and low <= v <= high for v in value)
    ):
        raise CheckpointError(
            f"{shown(path)}: '{TRAIN_SIZE_KEY}' must be [height, width], two ints from {low} "
            f"to {high}, got {_short(value)}"
        )
    return int(value[0]), int(value[1])


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def load_vqvae(
    path: str | Path, map_location: str | torch.device = "cpu", prefix: str = "net."
) -> VQVAE2:
    """Rebuild the :class:`VQVAE2` of a ``VQVAETask``/``BlindTask`` checkpoint, in eval mode.

    Args:
        path: the ``.ckpt`` file.
        map_location: device for the tensors.
        prefix: state-dict prefix of the network inside the task.

    Raises:
        CheckpointError: one line naming the file and the key: no or malformed network sizes,
            weights that do not fit them, or NaN/infinite weights.
    """
    return vqvae_from_checkpoint(load_checkpoint(path, map_location), path, prefix)


def vqvae_from_checkpoint(ckpt: dict[str, Any], path: str | Path, prefix: str = "net.") -> VQVAE2:
    """:func:`load_vqvae` on a checkpoint already read by :func:`load_checkpoint`.

    Raises:
        CheckpointError: as :func:`load_vqvae`.
    """
    path = Path(path)
    train_size(ckpt, path)  # a malformed size is refused by every reader, not only remove
    config = net_config(ckpt, path)
    key = NET_CONFIG_KEY if NET_CONFIG_KEY in ckpt else "hyper_parameters.net_config"
    check_net_config(config, path, key)
    state = {k[len(prefix) :]: v for k, v in ckpt["state_dict"].items() if k.startswith(prefix)}
    if not state:
        raise CheckpointError(f"{path}: the state_dict holds no weight under {prefix!r}")
    try:
        _check_weights(state, config, path)
        net = VQVAE2(**config)
        net.load_state_dict(state)
    except CheckpointError:
        raise
    except (RuntimeError, ValueError, TypeError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: cannot rebuild VQVAE2 from {key}: {reason}") from None
    _SOURCES[net] = str(path)
    return net.eval()


def source_of(net: VQVAE2) -> str | None:
    """The checkpoint ``net`` was rebuilt from by :func:`vqvae_from_checkpoint`, for messages."""
    return _SOURCES.get(net)
