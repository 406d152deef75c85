"""Refused checkpoints say what and why: payloads, training sizes, RNG states, channels.

* A checkpoint holding a callable (an ``exec`` payload, ``os.system``, a class, a numpy
  object array, ...) is refused with one line naming the global and the key that holds it;
  torch's advice to load it with ``weights_only=False`` never reaches the user, and the
  payload never runs (it would write a marker file).
* A training size outside [8, 8192], or not two ints, is refused by every command that reads
  the checkpoint, ``fit --ckpt_path`` included, before any work.
* An RNG state of the wrong type is refused at resume time, before training.
* A 1-channel network given RGB images (``evaluate``, ``remove``) names both channel counts.
"""

from __future__ import annotations

import builtins
import copy
import functools
import os
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import torch
from reliability_helpers import (
    NON_UTF8,
    TINY_RECIPE,
    Untouched,
    one_line_error,
    run,
    run_process,
    smooth,
)

from blindkit.models.vqvae2 import VQVAE2

NET_KEY = "blindkit_net_config"
SIZE_KEY = "blindkit_train_size"
RNG_KEY = "blindkit_rng"
UNSAFE_ADVICE = ("weights_only=False", "will likely succeed")
MARKER = "PWNED"


class _Reduce:
    """Unpickling this calls ``fn(*args)`` (the safe loader must refuse it)."""

    def __init__(self, fn: Callable[..., Any], *args: Any) -> None:
        self.fn, self.args = fn, args

    def __reduce__(self) -> tuple[Any, ...]:
        return (self.fn, self.args)


class _Custom:
    """A plain class of a module: unpickling it would import this test module."""

    def __init__(self) -> None:
        self.value = 1


def _hook(*args: Any) -> None:
    """A module-level function (what a pickled "lambda-like" hook is)."""
    Path(MARKER).touch()


def _marker_code() -> str:
    return f"open({MARKER!r}, 'w').close()"


#: payload kind -> (the object, a word the error line must hold: the global torch refused).
PAYLOADS: dict[str, tuple[Callable[[], Any], str]] = {
    "exec": (lambda: _Reduce(exec, _marker_code()), "builtins.exec"),
    "eval": (lambda: _Reduce(eval, _marker_code()), "builtins.eval"),
    "os-system": (lambda: _Reduce(os.system, f"touch {MARKER}"), "system"),
    "subprocess-popen": (lambda: _Reduce(subprocess.Popen, ["touch", MARKER]), "Popen"),
    "builtins-print": (lambda: builtins.print, "builtins.print"),
    "functools-partial": (lambda: functools.partial(_hook, 1), "functools.partial"),
    "custom-class": (_Custom, "_Custom"),
    "numpy-object-array": (lambda: np.array([1, "a", None], dtype=object), "_reconstruct"),
    "module-function": (lambda: _hook, "_hook"),
    "hook-call": (lambda: _Reduce(_hook), "_hook"),
}


def _save(ckpt_dict: dict[str, Any], path: Path, edit: Callable[[dict[str, Any]], None]) -> Path:
    c = copy.deepcopy(ckpt_dict)
    edit(c)
    torch.save(c, path)
    return path


def _refused(res: Any, path: Path, *names: str) -> str:
    line = one_line_error(res, path, *names)
    for advice in UNSAFE_ADVICE:
        assert advice not in res.err, res.err
    assert not Path(MARKER).exists(), "a pickle payload ran"
    return line


@pytest.fixture
def image(tmp_path: Path) -> Path:
    path = tmp_path / "photo.png"
    cv2.imwrite(str(path), smooth(32, 32))
    return path


@pytest.mark.parametrize("kind", list(PAYLOADS))
def test_payload_in_callbacks_is_named(
    kind: str, ckpt_dict: dict, overlay_set: Path, tmp_path: Path
) -> None:
    make, name = PAYLOADS[kind]
    path = _save(
        ckpt_dict, tmp_path / "evil.ckpt", lambda c: c.update(callbacks={"Hook": [1, make()]})
    )
    keep = Untouched(path, overlay_set)
    res = run("evaluate", "--ckpt", path, "--overlay-set", overlay_set, "--out", "out")
    line = _refused(res, path, name, "callbacks.Hook[1]", "refused")
    assert "loads only tensors and plain data" in line
    assert not Path("out").exists()
    keep.check()


#: where -> how the payload is put there, and the key the line must name.
WHERE: dict[str, tuple[Callable[[dict[str, Any], Any], None], str]] = {
    "hyper-parameters": (lambda c, p: c["hyper_parameters"].update(evil=p), "hyper_parameters"),
    "top-level": (lambda c, p: c.update(evil=p), "evil"),
    "optimizer-state": (lambda c, p: c["optimizer_states"].append(p), "optimizer_states[1]"),
}


@pytest.mark.parametrize("where", list(WHERE))
@pytest.mark.parametrize(
    "command", ["remove", "export", "fit-ckpt_path"], ids=["remove", "export", "fit"]
)
def test_payload_refused_by_every_reader(
    where: str, command: str, ckpt_dict: dict, image: Path, tmp_path: Path
) -> None:
    put, key = WHERE[where]
    path = _save(ckpt_dict, tmp_path / "evil.ckpt", lambda c: put(c, _Reduce(exec, _marker_code())))
    keep = Untouched(path, image)
    res = _run_reader(command, path, image, tmp_path)
    _refused(res, path, "builtins.exec", key)
    assert not (tmp_path / "out").exists()
    keep.check()


def _run_reader(command: str, path: Path, image: Path, tmp_path: Path) -> Any:
    out = tmp_path / "out"
    if command == "remove":
        return run("remove", image, "--ckpt", path, "--out", out, "--no-progress")
    if command == "export":
        return run("export", "--ckpt", path, "--format", "torchscript", "--out", out / "e.pt")
    if command == "evaluate":
        return run("evaluate", "--ckpt", path, "--overlay-set", image.parent, "--out", out)
    assert command == "fit-ckpt_path"
    return run(
        "fit",
        *("--config", TINY_RECIPE, "--ckpt_path", path, "--trainer.max_steps", "4"),
        *("--trainer.default_root_dir", out),
    )


#: Training sizes a checkpoint may not claim.
BAD_SIZES: dict[str, Any] = {
    "60000x60000": [60000, 60000],
    "8193-wide": [32, 8193],
    "below-8": [4, 4],
    "zero": [0, 32],
    "negative": [-32, 32],
    "floats": [32.0, 32.0],
    "bools": [True, True],
    "string": "32x32",
    "strings": ["32", "32"],
    "three-sides": [32, 32, 3],
    "one-side": [32],
    "nested": [[32, 32], [32, 32]],
}


@pytest.mark.parametrize("size", list(BAD_SIZES))
def test_bad_training_size_refused_by_remove(
    size: str, ckpt_dict: dict, image: Path, tmp_path: Path
) -> None:
    path = _save(ckpt_dict, tmp_path / "size.ckpt", lambda c: c.update({SIZE_KEY: BAD_SIZES[size]}))
    keep = Untouched(path, image)
    res = run("remove", image, "--ckpt", path, "--out", tmp_path / "out", "--no-progress")
    line = one_line_error(res, path, SIZE_KEY)
    assert "8 to 8192" in line
    assert not (tmp_path / "out").exists()
    keep.check()


@pytest.mark.parametrize("command", ["evaluate", "export", "fit-ckpt_path"])
def test_huge_training_size_refused_by_every_reader(
    command: str, ckpt_dict: dict, overlay_set: Path, image: Path, tmp_path: Path
) -> None:
    path = _save(ckpt_dict, tmp_path / "size.ckpt", lambda c: c.update({SIZE_KEY: [60000, 60000]}))
    keep = Untouched(path, overlay_set, image)
    if command == "evaluate":
        res = run("evaluate", "--ckpt", path, "--overlay-set", overlay_set, "--out", "out")
    else:
        res = _run_reader(command, path, image, tmp_path)
    one_line_error(res, path, SIZE_KEY, "60000")
    assert not (tmp_path / "out").exists() and not Path("out").exists()
    keep.check()


def test_good_training_size_still_works(ckpt: Path, image: Path, tmp_path: Path) -> None:
    """The control: the session's checkpoint (size [32, 32]) removes at its training size."""
    keep = Untouched(ckpt, image)
    res = run("remove", image, "--ckpt", ckpt, "--out", tmp_path / "out", "--no-progress")
    assert res.code == 0, res.err
    assert "longer side 32 px" in res.out
    assert (tmp_path / "out" / "photo.png").is_file()
    keep.check()


#: RNG states a resumed run cannot set (the task restores ``blindkit_rng`` before training).
BAD_RNG: dict[str, Callable[[], Any]] = {
    "list": lambda: [1, 2, 3],
    "string": lambda: "seed",
    "torch-list": lambda: {"torch": [0] * 5056},
    "torch-float-tensor": lambda: {"torch": torch.zeros(5056)},
    "torch-short-state": lambda: {"torch": torch.zeros(10, dtype=torch.uint8)},
    "no-torch": lambda: {"cuda": []},
    "cuda-string": lambda: {"torch": torch.get_rng_state(), "cuda": "x"},
}


@pytest.mark.parametrize("rng", list(BAD_RNG))
def test_bad_rng_state_refused_at_resume(rng: str, ckpt_dict: dict, tmp_path: Path) -> None:
    path = _save(ckpt_dict, tmp_path / "rng.ckpt", lambda c: c.update({RNG_KEY: BAD_RNG[rng]()}))
    keep = Untouched(path)
    before = torch.get_rng_state()
    res = _run_reader("fit-ckpt_path", path, tmp_path, tmp_path)
    one_line_error(res, path, RNG_KEY)
    assert not (tmp_path / "out").exists(), "training started"
    assert torch.equal(torch.get_rng_state(), before), "the process's RNG was changed"
    keep.check()


@pytest.fixture
def gray_ckpt(ckpt_dict: dict, tmp_path: Path) -> Path:
    """The session's checkpoint with a 1-channel network (its weights re-drawn)."""
    c = copy.deepcopy(ckpt_dict)
    c[NET_KEY] = {**c[NET_KEY], "in_channels": 1}
    torch.manual_seed(0)
    net = VQVAE2(**c[NET_KEY]).state_dict()
    c["state_dict"] = {k: v for k, v in c["state_dict"].items() if not k.startswith("net.")}
    c["state_dict"].update({f"net.{k}": v for k, v in net.items()})
    path = tmp_path / "gray.ckpt"
    torch.save(c, path)
    return path


def test_gray_network_given_rgb_overlay_set(
    gray_ckpt: Path, overlay_set: Path, tmp_path: Path
) -> None:
    keep = Untouched(gray_ckpt, overlay_set)
    res = run("evaluate", "--ckpt", gray_ckpt, "--overlay-set", overlay_set, "--out", "out")
    one_line_error(res, gray_ckpt, overlay_set, "takes 1-channel images", "3-channel images")
    assert not Path("out").exists()
    keep.check()


def test_gray_network_given_rgb_images_to_remove(
    gray_ckpt: Path, image: Path, tmp_path: Path
) -> None:
    keep = Untouched(gray_ckpt, image)
    res = run("remove", image, "--ckpt", gray_ckpt, "--out", tmp_path / "out", "--no-progress")
    one_line_error(res, gray_ckpt, image, "takes 1-channel images", "3-channel images")
    assert not (tmp_path / "out").exists()
    keep.check()


@pytest.mark.parametrize("content", ["good", "payload"])
def test_non_utf8_checkpoint_name(
    content: str, ckpt: Path, ckpt_dict: dict, tmp_path: Path
) -> None:
    """A checkpoint whose name is not UTF-8 is read, or refused by name (never a signal)."""
    raw = os.fsencode(tmp_path) + b"/model" + NON_UTF8 + b".ckpt"
    c = copy.deepcopy(ckpt_dict)
    if content == "payload":
        c["callbacks"] = {"Hook": _Reduce(exec, _marker_code())}
    torch.save(c, os.fsdecode(raw))
    keep = Untouched(tmp_path)
    out = os.fsencode(tmp_path) + b"/enc.pt"
    res = run_process(
        "export",
        "--ckpt",
        raw,
        "--format",
        "torchscript",
        "--out",
        out,
        "--example-size",
        "32",
        cwd=tmp_path,
    )
    if content == "good":
        assert res.code == 0, res.err
        assert os.path.isfile(out)
    else:
        _refused(res, Path(os.fsdecode(raw)), "builtins.exec", "callbacks.Hook")
        assert not os.path.exists(out)
    (Path(os.fsdecode(out))).unlink(missing_ok=True)
    keep.check()
