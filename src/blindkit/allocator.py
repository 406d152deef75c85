"""Keep freed CPU memory in the process, so that training steps stop page-faulting.

glibc's ``malloc`` hands every block above its *mmap threshold* to the kernel on ``free``.
The threshold adapts upwards, but never past 32 MiB on 64-bit Linux, and PyTorch's CPU
allocator has no cache of its own. So each activation over 32 MiB is mapped afresh on every
step and its pages are faulted in one by one. The Siamese step of ``BlindTask`` runs
``x_c``, ``x_c'`` and the natural images as one batch, twice the images of a plain step, and
at 128 px and batch 16 its activations cross that line where the plain step's do not: on a
2-core AMD EPYC (AVX2, 2026-12-23) the pair step took 75,000-96,000 page faults per step and
the image step none, which made a pair cost 2.2 images (``tests/benchmarks/train_step.py``,
``docs/benchmarks.md``).

:func:`retain_freed_memory` raises glibc's mmap and trim thresholds (``mallopt``), so freed
blocks stay in the heap and the next step reuses their pages. The resident set is the
high-water mark the step reaches anyway (1.14 -> 1.17 GB in that measurement). ``blindkit``
commands and :func:`blindkit.engine.run` call it once per process; a script that builds its
own ``Trainer`` can call it too.

It does nothing where it does not apply (not glibc, e.g. macOS, Windows or musl) or where the
user chose: ``BLINDKIT_RETAIN_FREED_MEMORY=0`` switches it off, and a process started with
``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_`` or a ``glibc.malloc`` tunable keeps the
user's settings.

Example:
    >>> retain_freed_memory() in (True, False)
    True
"""

from __future__ import annotations

import ctypes
import os
import platform

__all__ = ["DEFAULT_LIMIT", "ENV", "retain_freed_memory"]

#: The opt-out: ``BLINDKIT_RETAIN_FREED_MEMORY=0`` leaves glibc's defaults alone.
ENV = "BLINDKIT_RETAIN_FREED_MEMORY"

#: Blocks below this many bytes stay in the heap when freed (1 GiB).
DEFAULT_LIMIT = 1 << 30

# mallopt parameters, from glibc's <malloc.h>.
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3

_USER_SETTINGS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")

_applied: int | None = None


def _user_chose() -> bool:
    if os.environ.get(ENV, "1").strip().lower() in ("0", "false", "no", "off"):
        return True
    if any(k in os.environ for k in _USER_SETTINGS):
        return True
    return "glibc.malloc." in os.environ.get("GLIBC_TUNABLES", "")


def retain_freed_memory(limit: int = DEFAULT_LIMIT) -> bool:
    """Keep freed blocks under ``limit`` bytes in the heap (glibc only); True if applied.

    Calling it again with the same ``limit`` does nothing more.

    Args:
        limit: the new mmap and trim thresholds in bytes, 1 MiB to 2 GiB.

    Raises:
        ValueError: ``limit`` out of that range.
    """
    global _applied
    if not (1 << 20) <= limit <= (1 << 31) - 1:
        raise ValueError(f"limit must be 1 MiB to 2 GiB in bytes, got {limit}")
    if _applied == limit:
        return True
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc" or _user_chose():
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    ok = mallopt(_M_TRIM_THRESHOLD, limit) == 1 and mallopt(_M_MMAP_THRESHOLD, limit) == 1
    if ok:
        _applied = limit
    return ok
