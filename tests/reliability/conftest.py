"""Fixtures of the bad-input suite: one tiny checkpoint, a tiny overlay set, a tiny COCO folder.

Built once per session (a 2-step ``blindkit fit`` of ``tiny_blind``) or written into
``tmp_path``; every command runs in-process (see ``reliability_helpers``).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from reliability_helpers import TINY_RECIPE, chdir, run, write_coco


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)


@pytest.fixture(scope="session")
def ckpt(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A checkpoint written by ``blindkit fit`` of ``tiny_blind`` after 2 steps (read-only)."""
    root = tmp_path_factory.mktemp("ckpt")
    with chdir(root):
        res = run(
            "fit",
            "--config",
            TINY_RECIPE,
            "--trainer.max_steps",
            "2",
            "--trainer.limit_val_batches",
            "0",
            "--trainer.default_root_dir",
            root,
        )
    assert res.code == 0, res.err[-2000:]
    (path,) = root.rglob("last.ckpt")
    path.chmod(0o444)
    return path


@pytest.fixture(scope="session")
def ckpt_dict(ckpt: Path) -> dict:
    """The checkpoint's content (copy before editing)."""
    return torch.load(ckpt, weights_only=True)


@pytest.fixture(scope="session")
def overlay_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4 samples at 32 px of one class ``box`` (read with ``blindkit evaluate``)."""
    from blindkit.data import shape_pairs
    from blindkit.data.overlay_set import write_overlay_set

    pairs = shape_pairs(4, 32, seed=7)
    samples = [
        {
            "image": pairs["image"][i],
            "overlay": pairs["overlay"][i],
            "overlay_mask": pairs["overlay_mask"][i],
            "class_name": "box",
            "record": {"i": i},
        }
        for i in range(4)
    ]
    root = tmp_path_factory.mktemp("overlay") / "set"
    return write_overlay_set(root, samples, {"source": "synthetic-shapes"})


@pytest.fixture
def coco(tmp_path: Path) -> Path:
    """A fresh tiny COCO folder (``images/``, ``ann.json``) in ``tmp_path/coco``."""
    return write_coco(tmp_path / "coco")
