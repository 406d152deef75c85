"""``--ckpt_path`` of ``blindkit fit | validate | test | predict``, checked against the recipe.

LightningCLI parses a checkpoint's hyper-parameters back into the model's arguments, and
imports the class their ``_class_path`` names. blindkit does neither: the checkpoint is read
with ``weights_only=True``, a checkpoint written by another model class is refused, the
recipe's arguments are kept (a note lists those that differ from the checkpoint's), and
weights that do not fit the recipe's model are refused in one line before Lightning loads
them.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from jsonargparse import Namespace
from lightning.pytorch import LightningModule
from torch.nn.parameter import is_lazy

from blindkit.checkpoint import (
    NET_CONFIG_KEY,
    CheckpointError,
    listed,
    load_checkpoint,
    train_size,
    weight_mismatch,
)
from blindkit.files import shown

__all__ = [
    "RNG_KEY",
    "ResumeCheckpoint",
    "check_rng_states",
    "check_weights",
    "read_resume_checkpoint",
]

#: Where a blindkit task saves its RNG states (``torch``, and ``cuda`` where CUDA ran); its
#: ``on_load_checkpoint`` restores them. Lightning itself restores no RNG state.
RNG_KEY = "blindkit_rng"

#: ``ckpt_path`` values that Lightning resolves itself (no file to check).
LIGHTNING_CKPT_NAMES = ("last", "best", "hpc")

#: Hyper-parameter keys that blindkit or Lightning write and that are not constructor
#: arguments (``net_config`` is in checkpoints written before ``blindkit_net_config``).
NOT_ARGUMENTS = ("_class_path", "_instantiator", "net_config")

_MAX_LISTED = 4


@dataclass
class ResumeCheckpoint:
    """What :func:`check_weights` needs of a checkpoint (the tensors are not kept).

    Attributes:
        path: the file.
        shapes: state-dict key -> tensor shape.
        net_config: the saved :class:`~blindkit.models.VQVAE2` arguments, if any.
    """

    path: str
    shapes: dict[str, tuple[int, ...]]
    net_config: dict[str, Any] | None


def _plain(value: Any) -> Any:
    if isinstance(value, Namespace):
        value = value.as_dict()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _class_names(class_path: str) -> set[str]:
    """``class_path`` and the defining module's spelling of it, if already imported."""
    names = {class_path}
    module, _, name = class_path.rpartition(".")
    cls = getattr(sys.modules.get(module), name, None)  # never imports anything
    if isinstance(cls, type):
        names.add(f"{cls.__module__}.{cls.__qualname__}")
    return names


def _listed(items: list[str]) -> str:
    return listed(items, _MAX_LISTED)


def _short(value: Any, limit: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _rng_problem(state: Any) -> str | None:
    """Why ``state`` is not a CPU generator state (``None``: it is one)."""
    if not isinstance(state, torch.Tensor) or state.dtype != torch.uint8 or state.ndim != 1:
        what = (
            f"a {state.dtype} tensor of shape {list(state.shape)}"
            if isinstance(state, torch.Tensor)
            else f"a {type(state).__name__}"
        )
        return f"must be an RNG state (a uint8 tensor of torch.get_rng_state()), got {what}"
    if state.device.type == "cpu":
        try:  # a generator of its own: the process's RNG is not touched
            torch.Generator().set_state(state)
        except (RuntimeError, ValueError) as exc:
            line = str(exc).strip().splitlines()
            return f"is not a valid RNG state ({line[0] if line else type(exc).__name__})"
    return None


def check_rng_states(ckpt: dict[str, Any], path: str) -> None:
    """Refuse, before training, RNG states that the task's ``on_load_checkpoint`` cannot set.

    Raises:
        CheckpointError: names the file and the key (``blindkit_rng.torch``).
    """
    rng = ckpt.get(RNG_KEY)
    if rng is None:
        return
    if not isinstance(rng, dict):
        raise CheckpointError(
            f"{shown(path)}: '{RNG_KEY}' must be a mapping of RNG states (torch, cuda), got "
            f"a {type(rng).__name__}"
        )
    if not rng:
        return
    states = [("torch", rng.get("torch"))]
    cuda = rng.get("cuda", [])
    if not isinstance(cuda, (list, tuple)):
        raise CheckpointError(
            f"{shown(path)}: '{RNG_KEY}.cuda' must be a list of RNG states, got a "
            f"{type(cuda).__name__}"
        )
    states += [(f"cuda[{i}]", s) for i, s in enumerate(cuda)]
    for key, state in states:
        problem = _rng_problem(state)
        if problem is not None:
            raise CheckpointError(f"{shown(path)}: '{RNG_KEY}.{key}' {problem}")


def read_resume_checkpoint(
    path: str, model: Namespace | None, note: Callable[[str], None] | None = None
) -> ResumeCheckpoint | None:
    """Check a ``--ckpt_path`` file against the recipe's model, before anything is built.

    Args:
        path: the ``--ckpt_path`` value.
        model: the parsed ``model`` of the recipe (``class_path`` and ``init_args``).
        note: called with a one-line note when the recipe's model arguments differ from the
            checkpoint's hyper-parameters (``print`` to stderr by default).

    Returns:
        The checkpoint's weight shapes and network sizes, or ``None`` for the values
        Lightning resolves itself (``last``, ``best``, ``hpc``, ``registry...``).

    Raises:
        CheckpointError: the file is missing or unreadable, its ``hyper_parameters`` are not
            a mapping, its training size or RNG states are malformed, there is no recipe
            model, or the checkpoint was written by another model class.
    """
    if path in LIGHTNING_CKPT_NAMES or path.startswith("registry"):
        return None
    ckpt = load_checkpoint(path)
    train_size(ckpt, path)  # read back by the task's on_load_checkpoint
    check_rng_states(ckpt, path)
    hparams = ckpt.get("hyper_parameters") or {}  # a mapping: load_checkpoint checks
    saved = hparams.get("_class_path")
    if model is None or not getattr(model, "class_path", None):
        what = f" (it was written by {saved})" if isinstance(saved, str) else ""
        raise CheckpointError(
            f"--ckpt_path {path} needs the recipe that trained it{what}: give --config RECIPE"
        )
    recipe_class = str(model.class_path)
    if saved is not None and (
        not isinstance(saved, str) or saved not in _class_names(recipe_class)
    ):
        raise CheckpointError(
            f"{path} was written by model {saved!r}, not the recipe's {recipe_class}; "
            "blindkit never imports a class a checkpoint names: give the recipe that trained it"
        )
    init_args = _plain(model.get("init_args") or {})
    differ = []
    for key, value in hparams.items():
        if key in NOT_ARGUMENTS:
            continue
        if key not in init_args:
            differ.append(f"{key} (checkpoint only)")
        elif init_args[key] != _plain(value):
            differ.append(f"{key} (checkpoint {_short(value)}, recipe {_short(init_args[key])})")
    if differ:
        message = (
            f"blindkit: note: {path}: the recipe's model arguments are used; they differ from "
            f"the checkpoint's in {_listed(differ)}"
        )
        if note is None:
            print(message, file=sys.stderr)
        else:
            note(message)
    state = ckpt["state_dict"]
    shapes = {str(k): tuple(v.shape) for k, v in state.items() if isinstance(v, torch.Tensor)}
    config = ckpt.get(NET_CONFIG_KEY, hparams.get("net_config"))
    return ResumeCheckpoint(str(path), shapes, config if isinstance(config, dict) else None)


def check_weights(ckpt: ResumeCheckpoint, model: torch.nn.Module) -> None:
    """Refuse, in one line, a checkpoint whose weights do not fit the recipe's model.

    Missing and unexpected keys count only where the model loads strictly
    (``strict_loading``); shapes always count.

    Raises:
        CheckpointError: names the network sizes that differ, or the first keys that do not
            fit.
    """
    parts: list[str] = []
    net = getattr(model, "net", None)
    own_config = getattr(net, "config", None)
    if isinstance(own_config, dict) and ckpt.net_config is not None:
        sizes = [
            f"{k} (checkpoint {ckpt.net_config.get(k)!r}, recipe {v!r})"
            for k, v in own_config.items()
            if _plain(ckpt.net_config.get(k)) != _plain(v)
        ]
        if sizes:
            parts.append(f"network sizes differ: {_listed(sizes)}")
    own = {k: tuple(v.shape) for k, v in model.state_dict().items() if not is_lazy(v)}
    if not parts:
        # A module that builds layers in configure_model has them only later.
        hook = getattr(type(model), "configure_model", None)
        builds_later = hook is not getattr(LightningModule, "configure_model", None)
        names = getattr(model, "strict_loading", True) and not builds_later
        parts += weight_mismatch(own, ckpt.shapes, names, ("checkpoint", "model"))
    if parts:
        raise CheckpointError(
            f"{ckpt.path} does not fit the recipe's model ({'; '.join(parts)}); give the "
            "recipe that trained it"
        )
