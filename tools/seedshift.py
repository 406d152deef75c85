"""A pytest plugin that shifts every global seed, to see which margins hold only at one seed.

Learning tests assert margins after seeded training. A margin that holds at seed 0 alone is
tuned to the test's own draw. This plugin adds ``$SEED_SHIFT`` to every seed given to
``torch.manual_seed`` and to Lightning's ``seed_everything``, so the whole suite (or one file)
runs on other draws::

    SEED_SHIFT=1 PYTHONPATH=tools pytest -p seedshift -p no:cacheprovider

Tests that assert the seed value itself (a recorded ``seed_everything``) fail under it by
design; every other failure is a margin or an exact value that depends on the draw. Seeded
``torch.Generator`` objects are left alone. The 2026-12-23 sweep is in ``docs/extending.md``.
"""

from __future__ import annotations

import os
from typing import Any

import torch

SHIFT = int(os.environ.get("SEED_SHIFT", "0"))
_manual_seed = torch.manual_seed
_inside_seed_everything = False


def _shifted_manual_seed(seed: int) -> Any:
    return _manual_seed(int(seed) + (0 if _inside_seed_everything else SHIFT))


torch.manual_seed = _shifted_manual_seed  # type: ignore[assignment]
torch.random.manual_seed = _shifted_manual_seed  # type: ignore[assignment]

try:
    import lightning.fabric.utilities.seed as _fabric_seed
    import lightning.pytorch as _pl
except ImportError:  # torch-only use
    pass
else:
    _seed_everything = _fabric_seed.seed_everything

    def _shifted_seed_everything(
        seed: int | None = None, workers: bool = False, verbose: bool = True
    ) -> int:
        """Seed everything once with ``seed + SHIFT`` (its own torch call is not shifted again)."""
        global _inside_seed_everything
        shifted = None if seed is None else int(seed) + SHIFT
        _inside_seed_everything = True
        try:
            return _seed_everything(shifted, workers=workers, verbose=verbose)
        finally:
            _inside_seed_everything = False

    _fabric_seed.seed_everything = _shifted_seed_everything
    _pl.seed_everything = _shifted_seed_everything
