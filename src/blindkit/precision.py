"""``precision: auto``: bf16-mixed where the hardware computes in bf16, 32-true elsewhere.

bf16-mixed is several times faster than fp32 for convolutions on CPUs with AMX or
AVX512-BF16 and on GPUs with bf16 units, and many times *slower* where bf16 is emulated:
on an AVX2-only CPU (an AMD EPYC, 2026-12-18) one VQ-VAE-2 training step at 64 px took 3.1 s
in bf16-mixed against 0.22 s in fp32. Recipes therefore ask for ``precision: auto``, which
blindkit (not Lightning) resolves before the Trainer is built, and an explicit ``bf16-mixed``
on a CPU without native bf16 gets one warning line.

Example:
    >>> resolve_precision("32-true", "cpu")
    '32-true'
    >>> resolve_precision("auto", "cpu") in ("bf16-mixed", "32-true")
    True
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import torch

__all__ = [
    "AUTO",
    "native_bf16",
    "resolve_precision",
    "resolve_trainer_precision",
    "warn_if_emulated",
]

#: The value of ``trainer.precision`` that blindkit resolves per machine.
AUTO = "auto"

_BF16 = ("bf16", "bf16-mixed", "bf16-true")


@functools.cache
def _cpu_bf16() -> bool:
    try:  # the check torch's own CPU bf16 kernels use (AVX512-BF16 or AMX)
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def _uses_cuda(accelerator: Any) -> bool:
    name = str(accelerator or "auto").lower()
    return name in ("gpu", "cuda") or (name == "auto" and torch.cuda.is_available())


def native_bf16(accelerator: Any = "auto") -> bool:
    """Whether ``accelerator`` (a Trainer's: ``"cpu"``, ``"gpu"``, ``"auto"``) computes in bf16."""
    if _uses_cuda(accelerator):
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return _cpu_bf16()


def resolve_precision(precision: Any, accelerator: Any = "auto") -> Any:
    """Lightning's precision for ``precision`` on this machine.

    Args:
        precision: a Trainer ``precision`` value, or ``"auto"``.
        accelerator: the Trainer's accelerator.

    Returns:
        ``"auto"`` becomes ``"bf16-mixed"`` where :func:`native_bf16`, else ``"32-true"``;
        any other value is returned as given.
    """
    if precision == AUTO:
        return "bf16-mixed" if native_bf16(accelerator) else "32-true"
    return precision


def warn_if_emulated(precision: Any, accelerator: Any = "auto", where: str = "trainer") -> None:
    """One warning line when ``precision`` is bf16 on a CPU that only emulates it."""
    if str(precision) in _BF16 and not _uses_cuda(accelerator) and not _cpu_bf16():
        warnings.warn(
            f"{where}: precision {precision} on a CPU without native bf16 (no AMX/AVX512-BF16;"
            f" torch reports {torch.backends.cpu.get_cpu_capability()}) is emulated and many"
            " times slower than 32-true; use precision: auto or 32-true",
            stacklevel=3,
        )


def resolve_trainer_precision(
    parts: Sequence[Mapping[str, Any]],
    args: Sequence[str] = (),
    where: str = "trainer",
    warn: bool = True,
) -> tuple[list[dict[str, Any]], list[str]]:
    """Resolve ``trainer.precision`` in recipe parts (merged in order) and command-line args.

    The accelerator is the last one that the parts or ``--trainer.accelerator`` give; the
    precision that wins (the last given) is checked by :func:`warn_if_emulated` when ``warn``.

    Returns:
        Copies of ``parts`` and ``args`` with ``"auto"`` replaced.
    """
    accelerator: Any = "auto"
    final: Any = None
    for part in parts:
        trainer = part.get("trainer")
        if isinstance(trainer, Mapping):
            accelerator = trainer.get("accelerator", accelerator)
    out_args = list(args)
    for i, a in enumerate(out_args):
        if a == "--trainer.accelerator" and i + 1 < len(out_args):
            accelerator = out_args[i + 1]
        elif a.startswith("--trainer.accelerator="):
            accelerator = a.split("=", 1)[1]
    out_parts: list[dict[str, Any]] = []
    for part in parts:
        part = dict(part)
        trainer = part.get("trainer")
        if isinstance(trainer, Mapping) and "precision" in trainer:
            trainer = dict(trainer)
            trainer["precision"] = final = resolve_precision(trainer["precision"], accelerator)
            part["trainer"] = trainer
        out_parts.append(part)
    for i, a in enumerate(out_args):
        if a == "--trainer.precision" and i + 1 < len(out_args):
            out_args[i + 1] = final = str(resolve_precision(out_args[i + 1], accelerator))
        elif a.startswith("--trainer.precision="):
            final = resolve_precision(a.split("=", 1)[1], accelerator)
            out_args[i] = f"--trainer.precision={final}"
    if warn and final is not None:
        warn_if_emulated(final, accelerator, where)
    return out_parts, out_args
