"""What a recipe may import: the trust model of blindkit's command line.

A recipe (or a command-line flag) names classes and functions by import path
(``class_path: blindkit.models.VQVAE2``, ``optimizer: torch.optim.Adam``); importing a module
runs its code. blindkit imports, on behalf of a recipe, only

* registered components (built-ins, entry points, ``--plugins PATH``) and the packages that
  registered them,
* modules under ``blindkit``, ``torch``, ``lightning`` and blindkit's own dependencies
  ``kornia`` and ``torchmetrics``,
* modules the user allows explicitly (``blindkit --allow-import MODULE``, or
  :func:`allow_import`).

Anything else is refused with one line *before* it is imported. A checkpoint never chooses
what is imported (see :mod:`blindkit.resume`).

Example:
    >>> import_refusal("blindkit.models.VQVAE2") is None
    True
    >>> import_refusal("os.system") is not None
    True
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

from blindkit.error_lines import shown_value
from blindkit.registry import REGISTRY

__all__ = ["TRUSTED_ROOTS", "allow_import", "allowed_modules", "import_refusal", "looks_importable"]

#: Top-level packages a recipe may always import from.
TRUSTED_ROOTS = ("blindkit", "torch", "lightning", "kornia", "torchmetrics")

_allowed: set[str] = set()
_DOTTED = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)+$")
#: Suffixes of file names, which look like dotted paths (``last.ckpt``) but are not imports.
_FILE_SUFFIXES = {
    "ckpt", "pt", "pth", "json", "yaml", "yml", "png", "jpg", "jpeg", "txt", "csv", "onnx",
    "npz", "npy", "zip", "tar", "gz", "bin", "safetensors", "log", "md",
}  # fmt: skip


def allow_import(module: str) -> None:
    """Let recipes import ``module`` and its sub-modules (``--allow-import MODULE``)."""
    _allowed.add(module.strip())


def allowed_modules() -> list[str]:
    """The packages recipes may import now: trusted roots, plugin packages, allowed modules."""
    plugins = {e.obj.__module__.split(".")[0] for e in REGISTRY.list()}
    return sorted({*TRUSTED_ROOTS, *plugins, *_allowed})


def _under(path: str, module: str) -> bool:
    return path == module or path.startswith(module + ".")


def looks_importable(value: str) -> bool:
    """Whether a string names something importable (``pkg.mod.Name`` of an installed ``pkg``).

    File names (``last.ckpt``) and strings whose first part is no installed module are not.
    """
    if not _DOTTED.match(value) or value.rsplit(".", 1)[-1].lower() in _FILE_SUFFIXES:
        return False
    try:
        if Path(value).exists():
            return False
    except (OSError, ValueError):  # too long for a file name, or a NUL: not a file either
        pass
    try:  # a top-level spec search reads no module code
        return importlib.util.find_spec(value.split(".")[0]) is not None
    except (ImportError, ValueError):
        return False


def import_refusal(path: str) -> str | None:
    """Why a recipe may not import ``path`` (``None``: it may), checked before any import."""
    if "." not in path:
        return None  # a short name: resolved by the registry, or refused as unknown
    if any(e.import_path == path for e in REGISTRY.list()):
        return None
    if any(_under(path, m) for m in allowed_modules()):
        return None
    root = path.split(".")[0]
    return (
        f"{shown_value(path)} is not imported: a recipe may import only registered components, "
        f"{', '.join(m + '.*' for m in TRUSTED_ROOTS)} and plugins; load its plugin with "
        f"--plugins PATH or allow it with --allow-import {root}"
    )
